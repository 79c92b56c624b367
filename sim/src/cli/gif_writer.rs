//! An episode's front-camera video as an animated GIF (2x upscaled, 10 Hz, looping).

use std::fs;
use std::path::Path;

use anyhow::{bail, Context, Result};

/// Reads an 8-bit RGB PNG as (width, height, RGB bytes).
fn read_rgb(path: &Path) -> Result<(u32, u32, Vec<u8>)> {
    let img = crate::episode::read_rgb_png(path)?;
    Ok((img.width, img.height, img.data.into_iter().flatten().collect()))
}

/// Writes `frames` (front RGB PNG paths, in order) to `out` via a temp file and rename.
pub fn write_gif(frames: &[std::path::PathBuf], out: &Path, delay_cs: u16) -> Result<()> {
    if frames.is_empty() {
        bail!("no front-camera frames to animate");
    }
    let images = frames
        .iter()
        .map(|p| {
            read_rgb(p).map(|(width, height, rgb)| RgbFrame {
                name: p.display().to_string(),
                width,
                height,
                rgb,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    write_rgb_gif(&images, out, delay_cs)
}

/// One frame of an animation: RGB bytes, row by row; `name` says where it came from in
/// messages.
pub struct RgbFrame {
    pub name: String,
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

/// Writes `frames` (all of one size) to `out` as a looping GIF at twice their size, via a
/// temp file and rename.
pub fn write_rgb_gif(frames: &[RgbFrame], out: &Path, delay_cs: u16) -> Result<()> {
    if frames.is_empty() {
        bail!("no frames to animate");
    }
    nrvlm_core::fs::write_atomic_via(out, |tmp: &Path| -> Result<()> {
        let file = fs::File::create(tmp).with_context(|| tmp.display().to_string())?;
        let (w0, h0) = (frames[0].width, frames[0].height);
        let (w, h) = (w0 * 2, h0 * 2);
        let mut encoder = gif::Encoder::new(std::io::BufWriter::new(file), w as u16, h as u16, &[])
            .context("starting the GIF")?;
        encoder.set_repeat(gif::Repeat::Infinite).context("GIF loop")?;
        for f in frames {
            let (fw, fh, rgb) = (f.width, f.height, &f.rgb);
            if (fw, fh) != (w0, h0) {
                bail!("{}: {fw}x{fh}, the first frame is {w0}x{h0}", f.name);
            }
            let mut big = Vec::with_capacity((w * h * 3) as usize);
            for y in 0..h {
                for x in 0..w {
                    let i = (((y / 2) * fw + x / 2) * 3) as usize;
                    big.extend_from_slice(&rgb[i..i + 3]);
                }
            }
            let mut frame = gif::Frame::from_rgb_speed(w as u16, h as u16, &big, 10);
            frame.delay = delay_cs;
            encoder.write_frame(&frame).context("writing a GIF frame")?;
        }
        Ok(())
    })
}
