//! RGB-D image observations for the image-based baseline ([`crate::models::ibc`]): the cameras'
//! colour and depth at one frame, stored compactly (8-bit colour, depth in millimetres as
//! the dataset's PNGs hold it, so recorded and live observations are the same numbers),
//! resized to the model's side by nearest neighbour, and batched into the
//! `(B, cameras, 4, H, W)` tensor the model reads: colour in [-0.5, 0.5], depth in metres
//! minus 1 (the cameras look at the table from about a metre).

use candle_core::{Device, Tensor};
use nrvlm_sim::camera::Image;
use nrvlm_sim::dataset::reader::{read_depth, read_rgb, RecordedEpisode};
use nrvlm_sim::scene::Scene;

use crate::error::{PolicyError, Result};

/// The cameras' images at one frame, `side` x `side` each.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbdImages {
    pub side: usize,
    pub cameras: usize,
    /// `cameras * side * side` RGB triples, row-major per camera.
    pub rgb: Vec<[u8; 3]>,
    /// Millimetres, 0 where the camera sees nothing.
    pub depth_mm: Vec<u16>,
}

/// Nearest-neighbour resampling of a `w` x `h` image to `side` x `side`.
fn resample<T: Copy>(data: &[T], w: usize, h: usize, side: usize) -> Vec<T> {
    let mut out = Vec::with_capacity(side * side);
    for y in 0..side {
        let sy = (y * h) / side;
        for x in 0..side {
            out.push(data[sy * w + (x * w) / side]);
        }
    }
    out
}

fn millimetres(metres: f32) -> u16 {
    (f64::from(metres) * 1000.0).round().clamp(0.0, 65535.0) as u16
}

impl RgbdImages {
    fn push(&mut self, rgb: &Image<[u8; 3]>, depth: &[f32], w: usize, h: usize) -> Result<()> {
        if rgb.data.len() != w * h || depth.len() != w * h {
            return Err(PolicyError::Invalid(format!(
                "a camera's colour and depth images differ in size ({} and {} pixels, {w}x{h} expected)",
                rgb.data.len(),
                depth.len()
            )));
        }
        self.rgb.extend(resample(&rgb.data, w, h, self.side));
        let mm: Vec<u16> = depth.iter().map(|&d| millimetres(d)).collect();
        self.depth_mm.extend(resample(&mm, w, h, self.side));
        self.cameras += 1;
        Ok(())
    }

    fn empty(side: usize) -> RgbdImages {
        RgbdImages {
            side,
            cameras: 0,
            rgb: Vec::new(),
            depth_mm: Vec::new(),
        }
    }

    /// The recorded images of `cameras` at `frame` (frame 0 and every keyframe have all
    /// four cameras).
    pub fn recorded(
        ep: &RecordedEpisode,
        frame: usize,
        cameras: &[String],
        side: usize,
    ) -> Result<RgbdImages> {
        let mut out = RgbdImages::empty(side);
        for c in cameras {
            let rgb = read_rgb(ep, c, frame)?;
            let (w, h, depth) = read_depth(ep, c, frame)?;
            out.push(&rgb, &depth, w as usize, h as usize)?;
        }
        Ok(out)
    }

    /// `cameras` rendered from the live scene.
    pub fn live(scene: &Scene, cameras: &[String], side: usize) -> Result<RgbdImages> {
        let all = scene.cameras();
        let mut out = RgbdImages::empty(side);
        for name in cameras {
            let camera = all
                .iter()
                .find(|c| &c.name == name)
                .ok_or_else(|| PolicyError::Invalid(format!("the scene has no camera '{name}'")))?;
            let f = scene.render(camera);
            out.push(
                &f.rgb,
                &f.depth.data,
                f.depth.width as usize,
                f.depth.height as usize,
            )?;
        }
        Ok(out)
    }

    /// The model's input for a batch: `(B, cameras, 4, side, side)`.
    pub fn batch(images: &[&RgbdImages], device: &Device) -> Result<Tensor> {
        let first = images
            .first()
            .ok_or_else(|| PolicyError::Invalid("an empty image batch".into()))?;
        let (side, cams) = (first.side, first.cameras);
        let plane = side * side;
        let mut flat = Vec::with_capacity(images.len() * cams * 4 * plane);
        for im in images {
            if im.side != side || im.cameras != cams {
                return Err(PolicyError::Invalid(
                    "images of different shapes in one batch".into(),
                ));
            }
            for c in 0..cams {
                let rgb = &im.rgb[c * plane..(c + 1) * plane];
                for ch in 0..3 {
                    flat.extend(rgb.iter().map(|p| f32::from(p[ch]) / 255.0 - 0.5));
                }
                let depth = &im.depth_mm[c * plane..(c + 1) * plane];
                flat.extend(depth.iter().map(|&d| f32::from(d) / 1000.0 - 1.0));
            }
        }
        Ok(Tensor::from_vec(
            flat,
            (images.len(), cams, 4, side, side),
            device,
        )?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resampling_and_batching_keep_pixels_where_they_were() {
        let w = 4;
        let rgb = Image {
            width: 4,
            height: 4,
            data: (0..16u8).map(|i| [i * 10, 0, 255]).collect(),
        };
        let depth: Vec<f32> = (0..16).map(|i| 1.0 + i as f32 * 0.001).collect();
        let mut im = RgbdImages::empty(2);
        im.push(&rgb, &depth, w, 4).unwrap();
        // 2x2 from 4x4: pixels (0,0), (2,0), (0,2), (2,2).
        assert_eq!(
            im.rgb.iter().map(|p| p[0]).collect::<Vec<_>>(),
            vec![0, 20, 80, 100]
        );
        assert_eq!(im.depth_mm, vec![1000, 1002, 1008, 1010]);
        let t = RgbdImages::batch(&[&im, &im], &Device::Cpu).unwrap();
        assert_eq!(t.dims(), &[2, 1, 4, 2, 2]);
        let v = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert!((v[1] - (20.0 / 255.0 - 0.5)).abs() < 1e-6);
        assert!(
            (v[16 + 8 + 3] - 0.5).abs() < 1e-6,
            "blue of pixel 3 of the second image"
        );
        assert!((v[12 + 1] - 0.002).abs() < 1e-6, "depth of pixel 1");
        assert!(im.push(&rgb, &depth[..8], w, 4).is_err());
    }
}
