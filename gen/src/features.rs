//! Small visual features computed in plain Rust: block-averaged thumbnails of frames, the input
//! of the `nrvlm` captioner and the key of the `retrieval` baseline.

use image::RgbImage;

/// A depth map in metres.
#[derive(Clone, Debug)]
pub struct DepthMap {
    pub width: u32,
    pub height: u32,
    pub metres: Vec<f32>,
}

/// Depth beyond this reads as 255 in a thumbnail.
pub const DEPTH_RANGE_M: f32 = 2.5;

fn block_average(width: u32, height: u32, size: usize, sample: impl Fn(u32, u32) -> f32) -> Vec<f32> {
    let mut out = Vec::with_capacity(size * size);
    for oy in 0..size {
        let y0 = (oy as u64 * height as u64 / size as u64) as u32;
        let y1 = (((oy + 1) as u64 * height as u64 / size as u64) as u32).max(y0 + 1);
        for ox in 0..size {
            let x0 = (ox as u64 * width as u64 / size as u64) as u32;
            let x1 = (((ox + 1) as u64 * width as u64 / size as u64) as u32).max(x0 + 1);
            let mut sum = 0.0;
            for y in y0..y1.min(height) {
                for x in x0..x1.min(width) {
                    sum += sample(x, y);
                }
            }
            out.push(sum / ((y1 - y0) * (x1 - x0)) as f32);
        }
    }
    out
}

/// A `channels x size x size` thumbnail in 0..=255 (RGB planes, then depth when given).
pub fn thumbnail(rgb: &RgbImage, depth: Option<&DepthMap>, size: usize) -> Vec<u8> {
    let (w, h) = rgb.dimensions();
    let mut out = Vec::with_capacity(4 * size * size);
    for c in 0..3 {
        let plane = block_average(w, h, size, |x, y| f32::from(rgb.get_pixel(x, y).0[c]));
        out.extend(plane.into_iter().map(|v| v.round().clamp(0.0, 255.0) as u8));
    }
    if let Some(d) = depth {
        let plane = block_average(d.width, d.height, size, |x, y| {
            let m = d.metres[(y * d.width + x) as usize];
            if m <= 0.0 {
                255.0
            } else {
                (m / DEPTH_RANGE_M * 255.0).min(255.0)
            }
        });
        out.extend(plane.into_iter().map(|v| v.round().clamp(0.0, 255.0) as u8));
    }
    out
}

/// The retrieval key of a clip: 8x8 RGB thumbnails of its first and last frames, centred and
/// scaled to unit length (so the dot product is a cosine similarity).
pub fn retrieval_key(frames: &[RgbImage]) -> Vec<f32> {
    let mut v: Vec<f32> = Vec::new();
    if let (Some(first), Some(last)) = (frames.first(), frames.last()) {
        for f in [first, last] {
            v.extend(thumbnail(f, None, 8).into_iter().map(f32::from));
        }
    }
    let mean = v.iter().sum::<f32>() / v.len().max(1) as f32;
    v.iter_mut().for_each(|x| *x -= mean);
    let norm = v.iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-6);
    v.iter_mut().for_each(|x| *x /= norm);
    v
}

/// A recorded `camera` frame of `ep` as an `image` RGB image.
pub fn read_rgb(
    ep: &nrvlm_sim::dataset::reader::RecordedEpisode,
    camera: &str,
    frame: usize,
) -> crate::error::Result<image::RgbImage> {
    let img = nrvlm_sim::dataset::reader::read_rgb(ep, camera, frame)?;
    let bytes: Vec<u8> = img.data.into_iter().flatten().collect();
    image::RgbImage::from_raw(img.width, img.height, bytes).ok_or_else(|| {
        crate::error::GenError::Invalid(format!("{}: frame {frame} has a wrong size", ep.dir.display()))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thumbnails_average_blocks() {
        let mut img = RgbImage::new(4, 4);
        for (x, y, p) in img.enumerate_pixels_mut() {
            *p = image::Rgb([if x < 2 { 0 } else { 200 }, (y * 10) as u8, 7]);
        }
        let t = thumbnail(&img, None, 2);
        assert_eq!(t.len(), 12);
        assert_eq!(&t[0..4], &[0, 200, 0, 200]);
        assert_eq!(&t[4..8], &[5, 5, 25, 25]);
        let depth = DepthMap {
            width: 4,
            height: 4,
            metres: vec![1.25; 16],
        };
        let t = thumbnail(&img, Some(&depth), 2);
        assert_eq!(&t[12..16], &[128, 128, 128, 128]);
    }

    #[test]
    fn retrieval_keys_are_unit_length() {
        let mut img = RgbImage::new(16, 16);
        img.put_pixel(3, 3, image::Rgb([255, 0, 0]));
        let k = retrieval_key(&[img.clone(), img]);
        let n: f32 = k.iter().map(|x| x * x).sum();
        assert!((n - 1.0).abs() < 1e-4);
    }
}
