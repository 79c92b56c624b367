//! Episodes on disk, laid out the way RLBench users expect:
//!
//! ```text
//! <root>/<task>/variation<k>/<split>/episode<nnnn>/
//!     episode.json        EpisodeMeta: task, variation, seed, description, cameras, steps, success, versions
//!     low_dim.jsonl       one LowDimRecord per control tick
//!     <camera>_rgb/<frame>.png     8-bit RGB
//!     <camera>_depth/<frame>.png   16-bit depth in millimetres (0 = nothing hit)
//!     <camera>_mask/<frame>.png    16-bit part labels
//! ```
//!
//! An episode is written into a hidden temporary folder beside its final place and
//! renamed into it, so a killed run leaves no half episode. Frame file names are the
//! control tick index, zero-padded to 4 digits.

use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use nrvlm_core::time::ms_since;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::camera::{Camera, Image, Intrinsics};
use crate::render::RenderedFrame;
use crate::scene::Part;

/// The format tag of `episode.json`.
pub const FORMAT: &str = "nrvlm-episode/1";

/// A pose: position (m) and unit quaternion `[x, y, z, w]` with `w >= 0`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub position: [f64; 3],
    pub quaternion: [f64; 4],
}

impl From<&Isometry3<f64>> for Pose {
    fn from(iso: &Isometry3<f64>) -> Self {
        let t = iso.translation.vector;
        let q = iso.rotation;
        // q and -q are the same rotation; keep w >= 0 as PerAct does.
        let s = if q.w < 0.0 { -1.0 } else { 1.0 };
        Pose {
            position: [t.x, t.y, t.z],
            quaternion: [s * q.i, s * q.j, s * q.k, s * q.w],
        }
    }
}

impl From<&Pose> for Isometry3<f64> {
    fn from(p: &Pose) -> Self {
        let [x, y, z, w] = p.quaternion;
        Isometry3::from_parts(
            Translation3::new(p.position[0], p.position[1], p.position[2]),
            UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
        )
    }
}

/// A camera as recorded: pinhole intrinsics and its pose (camera-to-world, OpenCV axes).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraRecord {
    pub name: String,
    pub intrinsics: Intrinsics,
    /// Camera-to-world at frame 0; for a camera with `mount` "gripper", camera-to-gripper
    /// (the camera's world pose at frame t is `gripper_pose[t] * pose`).
    pub pose: Pose,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mount: Option<String>,
}

impl From<&Camera> for CameraRecord {
    fn from(c: &Camera) -> Self {
        CameraRecord {
            name: c.name.clone(),
            intrinsics: c.intrinsics,
            pose: Pose::from(&c.pose),
            mount: None,
        }
    }
}

/// The action that ends a step (its keyframe).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActionRecord {
    pub pose: Pose,
    pub gripper_open: bool,
    pub ignore_collisions: bool,
}

impl From<&ActionRecord> for crate::motion::Action {
    fn from(a: &ActionRecord) -> Self {
        crate::motion::Action {
            pose: (&a.pose).into(),
            gripper_open: a.gripper_open,
            ignore_collisions: a.ignore_collisions,
        }
    }
}

/// One step: the frames between two keyframes, the action and what it means.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    pub index: u32,
    /// The expert waypoint being executed at the keyframe.
    pub waypoint: usize,
    pub start_frame: usize,
    pub keyframe: usize,
    pub action: ActionRecord,
    pub verb: String,
    pub object: String,
    pub part: String,
    pub contact_point: Option<[f64; 3]>,
}

/// Versions of what produced the episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Versions {
    pub nrvlm_sim: String,
    pub rapier3d: String,
}

impl Default for Versions {
    fn default() -> Self {
        Versions {
            nrvlm_sim: env!("CARGO_PKG_VERSION").to_string(),
            rapier3d: "0.36".to_string(),
        }
    }
}

/// `episode.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMeta {
    pub format: String,
    pub task: String,
    pub variation: usize,
    pub split: String,
    pub index: usize,
    pub seed: u64,
    pub description: String,
    /// Other ways to say the goal (the first is `description`).
    pub descriptions: Vec<String>,
    pub control_dt: f64,
    pub frames: usize,
    pub keyframes: Vec<usize>,
    pub cameras: Vec<CameraRecord>,
    /// For each camera, the frames it has images of.
    pub image_frames: std::collections::BTreeMap<String, Vec<usize>>,
    /// Segmentation labels: mask value `i + 1` is `parts[i]`; 0 is background.
    pub parts: Vec<Part>,
    pub steps: Vec<StepRecord>,
    pub success: bool,
    pub failure: Option<String>,
    pub versions: Versions,
}

/// One line of `low_dim.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LowDimRecord {
    pub time: f64,
    pub joint_positions: [f64; 7],
    pub joint_velocities: [f64; 7],
    pub gripper_pose: Pose,
    pub gripper_open: bool,
}

/// The rendered images of one camera at one control tick.
#[derive(Clone, Debug)]
pub struct ImageRecord<'a> {
    pub camera: &'a str,
    pub frame: usize,
    pub images: &'a RenderedFrame,
}

#[derive(Debug, Error)]
pub enum EpisodeIoError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}:{line}: {message}", path.display())]
    Parse {
        path: PathBuf,
        line: usize,
        message: String,
    },
    #[error("{}: {message}", path.display())]
    Invalid { path: PathBuf, message: String },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> EpisodeIoError + '_ {
    move |source| EpisodeIoError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// An episode's place in a dataset, RLBench's layout: `<task>/variation<k>/<split>/episode<nnnn>`.
/// It is also the episode's id in instruction records.
pub fn episode_path(task: &str, variation: usize, split: &str, index: usize) -> String {
    format!("{task}/variation{variation}/{split}/episode{index:04}")
}

/// Where an episode lives under `root`.
pub fn episode_dir(root: &Path, meta: &EpisodeMeta) -> PathBuf {
    root.join(episode_path(&meta.task, meta.variation, &meta.split, meta.index))
}

/// PNG's compression for every image this crate writes: fdeflate's, lossless like
/// every PNG and several times faster to encode than the default.
const PNG_COMPRESSION: png::Compression = png::Compression::Fast;

/// A PNG file's bytes.
fn encode_png(
    path: &Path,
    width: u32,
    height: u32,
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
) -> Result<Vec<u8>, EpisodeIoError> {
    let mut bytes = Vec::new();
    let mut encoder = png::Encoder::new(&mut bytes, width, height);
    encoder.set_color(color);
    encoder.set_depth(depth);
    encoder.set_compression(PNG_COMPRESSION);
    let invalid = |e: png::EncodingError| EpisodeIoError::Invalid {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let mut writer = encoder.write_header().map_err(invalid)?;
    writer.write_image_data(data).map_err(invalid)?;
    writer.finish().map_err(invalid)?;
    Ok(bytes)
}

fn write_png(
    path: &Path,
    width: u32,
    height: u32,
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
) -> Result<(), EpisodeIoError> {
    let bytes = encode_png(path, width, height, color, depth, data)?;
    fs::write(path, bytes).map_err(io(path))
}

/// Writes an 8-bit RGB image as PNG (for `nrvlm-sim render`).
pub fn write_rgb_png(path: &Path, img: &Image<[u8; 3]>) -> Result<(), EpisodeIoError> {
    let data: Vec<u8> = img.data.iter().flatten().copied().collect();
    write_png(
        path,
        img.width,
        img.height,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        &data,
    )
}

fn u16_be(values: impl Iterator<Item = u16>) -> Vec<u8> {
    values.flat_map(u16::to_be_bytes).collect()
}

/// Wall time of writing an episode (ms).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WriteTimes {
    /// PNG encoding of every image.
    pub encode_ms: f64,
    /// Writing the files and renaming the folder into place.
    pub write_ms: f64,
}

/// The folder of one camera's images of one kind in an episode folder (`<camera>_<kind>`).
fn image_dir(dir: &Path, camera: &str, kind: &str) -> PathBuf {
    dir.join(format!("{camera}_{kind}"))
}

/// One image of an episode folder: `<camera>_<kind>/<frame:04>.png` (kind: one of
/// [`IMAGE_KINDS`]); the one place the layout's image names are spelt.
pub fn image_path(dir: &Path, camera: &str, kind: &str, frame: usize) -> PathBuf {
    image_dir(dir, camera, kind).join(format!("{frame:04}.png"))
}

fn write_images(dir: &Path, record: &ImageRecord<'_>, times: &mut WriteTimes) -> Result<(), EpisodeIoError> {
    let img = record.images;
    let (w, h) = (img.rgb.width, img.rgb.height);
    for kind in IMAGE_KINDS {
        let path = image_path(dir, record.camera, kind, record.frame);
        let clock = Instant::now();
        let bytes = match kind {
            "rgb" => {
                let data: Vec<u8> = img.rgb.data.iter().flatten().copied().collect();
                encode_png(&path, w, h, png::ColorType::Rgb, png::BitDepth::Eight, &data)?
            }
            "depth" => {
                let mm = img
                    .depth
                    .data
                    .iter()
                    .map(|&d| crate::convert::round_clamped(f64::from(d) * 1000.0, 65535) as u16);
                encode_png(
                    &path,
                    w,
                    h,
                    png::ColorType::Grayscale,
                    png::BitDepth::Sixteen,
                    &u16_be(mm),
                )?
            }
            _ => {
                let labels = img.labels.data.iter().copied();
                encode_png(
                    &path,
                    w,
                    h,
                    png::ColorType::Grayscale,
                    png::BitDepth::Sixteen,
                    &u16_be(labels),
                )?
            }
        };
        times.encode_ms += ms_since(clock);
        fs::write(&path, bytes).map_err(io(&path))?;
    }
    Ok(())
}

/// Writes an episode atomically and returns its folder. An existing episode at the
/// same place is replaced.
pub fn write_episode(
    root: &Path,
    meta: &EpisodeMeta,
    low_dim: &[LowDimRecord],
    images: &[ImageRecord<'_>],
) -> Result<PathBuf, EpisodeIoError> {
    write_episode_timed(root, meta, low_dim, images, &mut WriteTimes::default())
}

/// [`write_episode`], adding its encoding and writing time to `times`.
pub fn write_episode_timed(
    root: &Path,
    meta: &EpisodeMeta,
    low_dim: &[LowDimRecord],
    images: &[ImageRecord<'_>],
    times: &mut WriteTimes,
) -> Result<PathBuf, EpisodeIoError> {
    if low_dim.len() != meta.frames {
        return Err(EpisodeIoError::Invalid {
            path: episode_dir(root, meta),
            message: format!("{} low-dim records for {} frames", low_dim.len(), meta.frames),
        });
    }
    let target = episode_dir(root, meta);
    let parent = target
        .parent()
        .expect("episode folders have a parent")
        .to_path_buf();
    fs::create_dir_all(&parent).map_err(io(&parent))?;
    let tmp = parent.join(format!(
        ".{}.{}",
        target.file_name().and_then(|n| n.to_str()).unwrap_or("episode"),
        nrvlm_core::fs::temp_tag()
    ));
    if tmp.exists() {
        fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
    }
    fs::create_dir_all(&tmp).map_err(io(&tmp))?;
    let clock = Instant::now();
    let encoded_before = times.encode_ms;
    let result = (|| {
        let json = nrvlm_core::cli::json_pretty(meta);
        let meta_path = tmp.join("episode.json");
        fs::write(&meta_path, json).map_err(io(&meta_path))?;
        let mut lines = String::new();
        for r in low_dim {
            lines.push_str(&serde_json::to_string(r).expect("low-dim records serialise"));
            lines.push('\n');
        }
        let low_path = tmp.join("low_dim.jsonl");
        fs::write(&low_path, lines).map_err(io(&low_path))?;
        // Each camera's image folders once, not once per image.
        let cameras: std::collections::BTreeSet<&str> = images.iter().map(|r| r.camera).collect();
        for camera in cameras {
            for kind in IMAGE_KINDS {
                let sub = image_dir(&tmp, camera, kind);
                fs::create_dir(&sub).map_err(io(&sub))?;
            }
        }
        for record in images {
            write_images(&tmp, record, times)?;
        }
        if target.exists() {
            fs::remove_dir_all(&target).map_err(io(&target))?;
        }
        fs::rename(&tmp, &target).map_err(io(&target))
    })();
    if result.is_err() {
        let _ = fs::remove_dir_all(&tmp);
    }
    // Everything but the encoding is writing.
    times.write_ms += ms_since(clock) - (times.encode_ms - encoded_before);
    result.map(|()| target)
}

/// The image kinds written per camera and frame (`<camera>_<kind>/<frame:04>.png`).
pub const IMAGE_KINDS: [&str; 3] = ["rgb", "depth", "mask"];

/// Checks that every image `episode.json` lists is there and is a whole PNG of the
/// camera's size: the signature, an IHDR of the right width and height, and the IEND
/// chunk at the end (a deleted, replaced or truncated file fails). Cheap (two small
/// reads per file), so a resumed build can run it on every kept episode; decoding is
/// left to the readers.
pub fn verify_images(dir: &Path, meta: &EpisodeMeta) -> Result<(), EpisodeIoError> {
    use std::io::{Read, Seek, SeekFrom};
    const SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];
    const IEND: [u8; 12] = [0, 0, 0, 0, b'I', b'E', b'N', b'D', 0xae, 0x42, 0x60, 0x82];
    for (camera, frames) in &meta.image_frames {
        let size = meta
            .cameras
            .iter()
            .find(|c| &c.name == camera)
            .map(|c| (c.intrinsics.width, c.intrinsics.height))
            .ok_or_else(|| EpisodeIoError::Invalid {
                path: dir.join("episode.json"),
                message: format!("image_frames names camera '{camera}', which is not among its cameras"),
            })?;
        for kind in IMAGE_KINDS {
            for frame in frames {
                let path = image_path(dir, camera, kind, *frame);
                let invalid = |message: &str| EpisodeIoError::Invalid {
                    path: path.clone(),
                    message: message.to_string(),
                };
                let mut file = fs::File::open(&path).map_err(io(&path))?;
                let mut head = [0u8; 24];
                file.read_exact(&mut head)
                    .map_err(|_| invalid("too short to be a PNG"))?;
                if head[..8] != SIGNATURE || &head[12..16] != b"IHDR" {
                    return Err(invalid("not a PNG"));
                }
                let w = u32::from_be_bytes([head[16], head[17], head[18], head[19]]);
                let h = u32::from_be_bytes([head[20], head[21], head[22], head[23]]);
                if (w, h) != size {
                    return Err(invalid(&format!(
                        "{w}x{h} pixels, the camera's images are {}x{}",
                        size.0, size.1
                    )));
                }
                let mut tail = [0u8; 12];
                file.seek(SeekFrom::End(-12))
                    .and_then(|_| file.read_exact(&mut tail))
                    .map_err(|_| invalid("truncated PNG"))?;
                if tail != IEND {
                    return Err(invalid("truncated PNG (no IEND chunk at the end)"));
                }
            }
        }
    }
    Ok(())
}

/// Reads `episode.json` and `low_dim.jsonl`, checking that they agree.
pub fn read_episode(dir: &Path) -> Result<(EpisodeMeta, Vec<LowDimRecord>), EpisodeIoError> {
    let meta_path = dir.join("episode.json");
    let text = fs::read_to_string(&meta_path).map_err(io(&meta_path))?;
    let meta: EpisodeMeta = serde_json::from_str(&text).map_err(|e| EpisodeIoError::Parse {
        path: meta_path.clone(),
        line: e.line(),
        message: e.to_string(),
    })?;
    if meta.format != FORMAT {
        return Err(EpisodeIoError::Invalid {
            path: meta_path,
            message: format!("format '{}' is not '{FORMAT}'", meta.format),
        });
    }
    let low_path = dir.join("low_dim.jsonl");
    let text = fs::read_to_string(&low_path).map_err(io(&low_path))?;
    let mut records = Vec::new();
    for (i, line) in text.lines().enumerate() {
        records.push(serde_json::from_str(line).map_err(|e| EpisodeIoError::Parse {
            path: low_path.clone(),
            line: i + 1,
            message: e.to_string(),
        })?);
    }
    if records.len() != meta.frames {
        return Err(EpisodeIoError::Invalid {
            path: low_path,
            message: format!(
                "{} records but episode.json says {} frames",
                records.len(),
                meta.frames
            ),
        });
    }
    Ok((meta, records))
}

/// Decodes a PNG of the given colour type and bit depth into (width, height, bytes);
/// `what` names the expected kind in the error ("an 8-bit RGB").
fn decode_png(
    path: &Path,
    color: png::ColorType,
    depth: png::BitDepth,
    what: &str,
) -> Result<(u32, u32, Vec<u8>), EpisodeIoError> {
    let file = fs::File::open(path).map_err(io(path))?;
    let invalid = |message: String| EpisodeIoError::Invalid {
        path: path.to_path_buf(),
        message,
    };
    let mut reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .map_err(|e| invalid(e.to_string()))?;
    let mut buf = vec![
        0;
        reader
            .output_buffer_size()
            .ok_or_else(|| invalid("image too large".into()))?
    ];
    let info = reader.next_frame(&mut buf).map_err(|e| invalid(e.to_string()))?;
    if info.bit_depth != depth || info.color_type != color {
        return Err(invalid(format!("not {what} image")));
    }
    buf.truncate(info.buffer_size());
    Ok((info.width, info.height, buf))
}

/// Reads an 8-bit RGB PNG (a camera's colour image).
pub fn read_rgb_png(path: &Path) -> Result<Image<[u8; 3]>, EpisodeIoError> {
    let (width, height, bytes) = decode_png(path, png::ColorType::Rgb, png::BitDepth::Eight, "an 8-bit RGB")?;
    let data = bytes.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect();
    Ok(Image { width, height, data })
}

/// Reads a 16-bit grayscale PNG (depth in mm, or part labels).
fn read_u16_png(path: &Path, what: &str) -> Result<Image<u16>, EpisodeIoError> {
    let (width, height, bytes) = decode_png(
        path,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &format!("a 16-bit grayscale {what}"),
    )?;
    let data = bytes
        .chunks(2)
        .map(|b| u16::from_be_bytes([b[0], b[1]]))
        .collect();
    Ok(Image { width, height, data })
}

/// Reads a 16-bit depth PNG back into metres (for checks and loaders).
pub fn read_depth_png(path: &Path) -> Result<Image<f32>, EpisodeIoError> {
    let mm = read_u16_png(path, "depth")?;
    Ok(Image {
        width: mm.width,
        height: mm.height,
        data: mm.data.into_iter().map(|d| f32::from(d) / 1000.0).collect(),
    })
}

/// Reads a part-label PNG (value `i + 1` is `parts[i]` of the episode, 0 background).
pub fn read_mask_png(path: &Path) -> Result<Image<u16>, EpisodeIoError> {
    read_u16_png(path, "mask")
}
