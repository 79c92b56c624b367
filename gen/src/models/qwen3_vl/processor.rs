//! The Qwen2-VL / Qwen3-VL image processor: `smart_resize` to multiples of patch x merge, mean/std
//! normalisation, frames paired into temporal patches, and the patch order the vision tower
//! expects (merge blocks first, each patch flattened as channel, time, row, column).

use image::{imageops::FilterType, RgbImage};

use super::config::VisionConfig;

#[derive(Clone, Debug)]
pub struct ProcessorConfig {
    pub min_pixels: usize,
    pub max_pixels: usize,
    pub mean: [f32; 3],
    pub std: [f32; 3],
}

impl Default for ProcessorConfig {
    /// Qwen3-VL's `preprocessor_config.json`: shortest_edge 65,536 and longest_edge 16,777,216
    /// pixels, mean and std 0.5.
    fn default() -> Self {
        ProcessorConfig {
            min_pixels: 65_536,
            max_pixels: 16_777_216,
            mean: [0.5; 3],
            std: [0.5; 3],
        }
    }
}

impl ProcessorConfig {
    /// Qwen3-VL's `video_preprocessor_config.json` defaults: shortest_edge 131,072 and
    /// longest_edge 786,432 pixels over all frames, mean and std 0.5.
    pub fn video_default() -> ProcessorConfig {
        ProcessorConfig {
            min_pixels: 131_072,
            max_pixels: 786_432,
            ..Default::default()
        }
    }

    /// Reads `size.shortest_edge` / `size.longest_edge` (or `min_pixels` / `max_pixels`),
    /// `image_mean`, `image_std` from a (video) preprocessor config, `d` filling what is absent.
    pub fn from_json(v: &serde_json::Value, d: ProcessorConfig) -> ProcessorConfig {
        let get = |a: &str, b: &str| {
            v["size"][a]
                .as_u64()
                .or_else(|| v[b].as_u64())
                .map(|x| x as usize)
        };
        let triple = |k: &str, dflt: [f32; 3]| -> [f32; 3] {
            match v[k].as_array() {
                Some(a) if a.len() == 3 => [0, 1, 2].map(|i| a[i].as_f64().unwrap_or(dflt[i] as f64) as f32),
                _ => dflt,
            }
        };
        ProcessorConfig {
            min_pixels: get("shortest_edge", "min_pixels").unwrap_or(d.min_pixels),
            max_pixels: get("longest_edge", "max_pixels").unwrap_or(d.max_pixels),
            mean: triple("image_mean", d.mean),
            std: triple("image_std", d.std),
        }
    }
}

/// Height and width rounded to multiples of `factor` with the pixel count kept within bounds
/// (`qwen_vl_utils.smart_resize`).
pub fn smart_resize(
    height: usize,
    width: usize,
    factor: usize,
    min_pixels: usize,
    max_pixels: usize,
) -> (usize, usize) {
    let (h, w) = (height as f64, width as f64);
    let f = factor as f64;
    let mut hb = ((h / f).round() * f).max(f);
    let mut wb = ((w / f).round() * f).max(f);
    if hb * wb > max_pixels as f64 {
        let beta = (h * w / max_pixels as f64).sqrt();
        hb = ((h / beta / f).floor() * f).max(f);
        wb = ((w / beta / f).floor() * f).max(f);
    } else if hb * wb < min_pixels as f64 {
        let beta = (min_pixels as f64 / (h * w)).sqrt();
        hb = (h * beta / f).ceil() * f;
        wb = (w * beta / f).ceil() * f;
    }
    (hb as usize, wb as usize)
}

/// The video processor's `smart_resize`: the pixel budget covers all frames
/// (`t_bar * h * w`, `t_bar` the frame count rounded up to temporal patches).
pub fn smart_resize_video(
    frames: usize,
    height: usize,
    width: usize,
    temporal: usize,
    factor: usize,
    min_pixels: usize,
    max_pixels: usize,
) -> (usize, usize) {
    let (mut h, mut w) = (height as f64, width as f64);
    let f = factor as f64;
    if h < f || w < f {
        let scale = (f / h).max(f / w);
        h = (h * scale).floor();
        w = (w * scale).floor();
    }
    let t = (frames.div_ceil(temporal) * temporal) as f64;
    let mut hb = (h / f).round() * f;
    let mut wb = (w / f).round() * f;
    if t * hb * wb > max_pixels as f64 {
        let beta = (t * h * w / max_pixels as f64).sqrt();
        hb = ((h / beta / f).floor() * f).max(f);
        wb = ((w / beta / f).floor() * f).max(f);
    } else if t * hb * wb < min_pixels as f64 {
        let beta = (min_pixels as f64 / (t * h * w)).sqrt();
        hb = (h * beta / f).ceil() * f;
        wb = (w * beta / f).ceil() * f;
    }
    (hb as usize, wb as usize)
}

/// Flattened patches `(grid_t * grid_h * grid_w, C * tp * p * p)` and the grid `[t, h, w]`.
/// An odd number of frames repeats the last one (one image becomes two identical frames).
/// `video` sizes the frames as the video processor does (one budget for all frames), else as
/// the image processor does.
pub fn patches(
    frames: &[RgbImage],
    vc: &VisionConfig,
    pc: &ProcessorConfig,
    video: bool,
) -> (Vec<f32>, [usize; 3]) {
    let (p, m, tp, c) = (vc.patch_size, vc.spatial_merge_size, vc.temporal_patch_size, 3);
    let (w0, h0) = frames[0].dimensions();
    let (h, w) = if video {
        smart_resize_video(
            frames.len(),
            h0 as usize,
            w0 as usize,
            tp,
            p * m,
            pc.min_pixels,
            pc.max_pixels,
        )
    } else {
        smart_resize(h0 as usize, w0 as usize, p * m, pc.min_pixels, pc.max_pixels)
    };
    let mut planes: Vec<Vec<f32>> = frames
        .iter()
        .map(|f| {
            let r = image::imageops::resize(f, w as u32, h as u32, FilterType::CatmullRom);
            let mut v = vec![0f32; c * h * w];
            for (x, y, px) in r.enumerate_pixels() {
                for ch in 0..c {
                    v[ch * h * w + y as usize * w + x as usize] =
                        (f32::from(px.0[ch]) / 255.0 - pc.mean[ch]) / pc.std[ch];
                }
            }
            v
        })
        .collect();
    while !planes.len().is_multiple_of(tp) {
        planes.push(planes.last().expect("at least one frame").clone());
    }
    let (gt, gh, gw) = (planes.len() / tp, h / p, w / p);
    let row = c * tp * p * p;
    let mut out = Vec::with_capacity(gt * gh * gw * row);
    for t in 0..gt {
        for bh in 0..gh / m {
            for bw in 0..gw / m {
                for mh in 0..m {
                    for mw in 0..m {
                        let (py0, px0) = ((bh * m + mh) * p, (bw * m + mw) * p);
                        for ch in 0..c {
                            for dt in 0..tp {
                                let plane = &planes[t * tp + dt];
                                for py in 0..p {
                                    for px in 0..p {
                                        out.push(plane[ch * h * w + (py0 + py) * w + px0 + px]);
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    (out, [gt, gh, gw])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smart_resize_keeps_bounds_and_multiples() {
        assert_eq!(smart_resize(128, 128, 32, 65_536, 16_777_216), (256, 256));
        assert_eq!(smart_resize(128, 128, 8, 256, 1024), (32, 32));
        let (h, w) = smart_resize(480, 640, 28, 3136, 1_003_520);
        assert_eq!((h % 28, w % 28), (0, 0));
        assert_eq!((h, w), (476, 644));
        // Four 32x32 frames with a 1,024-pixel budget for the clip: 16x16 each.
        assert_eq!(smart_resize_video(4, 32, 32, 2, 8, 256, 1024), (16, 16));
        assert_eq!(
            smart_resize_video(8, 128, 128, 2, 32, 131_072, 786_432),
            (128, 128)
        );
        assert_eq!(smart_resize_video(8, 64, 64, 2, 32, 131_072, 786_432), (128, 128));
    }
}
