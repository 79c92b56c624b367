//! The LeRobot v3.0 writer (what `lerobot.datasets.lerobot_dataset.LeRobotDataset` loads
//! from a local `root`).
//!
//! One LeRobot frame per control tick (fps = 1 / control_dt = 20). Per frame:
//! - `observation.state` (8): the 7 joint positions (rad) and the gripper opening (1 open, 0 closed);
//! - `observation.joint_velocities` (7), `observation.ee_pose` (7: position m, quaternion xyzw);
//! - `action` (8): the next frame's `observation.state` (absolute joint targets; the last frame
//!   repeats its own);
//! - `action.keyframe` (9): the current step's keyframe action, PerAct's target: gripper
//!   position, quaternion xyzw, gripper open, ignore collisions;
//! - `step_index`, `subtask_index` (the step's instruction in `meta/subtasks.parquet`),
//!   `is_keyframe`;
//! - `observation.images.<camera>` (H, W, 3) as HF `Image` structs holding the PNG bytes;
//! - LeRobot's own `timestamp`, `frame_index`, `episode_index`, `index`, `task_index` (the
//!   goal description).
//!
//! Episodes are ordered split by split (`info.json` `splits` gives each one's range), then
//! by id. The episode table also carries `nrvlm/episode` (the id), `nrvlm/split`,
//! `nrvlm/step_instructions`, `nrvlm/step_start_frames` and `nrvlm/keyframes`. Depth and
//! masks are not exported: LeRobot has no convention for them (use the RLBench export).

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::{json, Value};

use super::parquet::{self, Table, Values};
use super::{create_parent, read_bytes, write_file, ExportEpisode, ExportError, Result};
use crate::episode::image_path;

pub const CODEBASE_VERSION: &str = "v3.0";
/// LeRobot's default size limit of one data file.
const DATA_FILE_MB: usize = 100;
const CHUNKS_SIZE: usize = 1000;
pub const STATE_NAMES: [&str; 8] = [
    "joint_1",
    "joint_2",
    "joint_3",
    "joint_4",
    "joint_5",
    "joint_6",
    "joint_7",
    "gripper_open",
];

/// Interns strings in first-seen order (tasks, subtasks).
#[derive(Default)]
struct Interned {
    index: BTreeMap<String, i64>,
    order: Vec<String>,
}

impl Interned {
    fn get(&mut self, s: &str) -> i64 {
        if let Some(&i) = self.index.get(s) {
            return i;
        }
        let i = self.order.len() as i64;
        self.index.insert(s.to_string(), i);
        self.order.push(s.to_string());
        i
    }
}

fn state_of(ep: &ExportEpisode, frame: usize) -> [f32; 8] {
    let r = &ep.low_dim[frame];
    let mut s = [0f32; 8];
    for (o, j) in s.iter_mut().zip(r.joint_positions) {
        *o = j as f32;
    }
    s[7] = if r.gripper_open { 1.0 } else { 0.0 };
    s
}

/// The per-frame columns of a run of episodes (one data file).
#[derive(Default)]
struct FrameColumns {
    state: Vec<f32>,
    velocities: Vec<f32>,
    ee_pose: Vec<f32>,
    action: Vec<f32>,
    keyframe_action: Vec<f32>,
    step_index: Vec<i64>,
    subtask_index: Vec<i64>,
    is_keyframe: Vec<bool>,
    timestamp: Vec<f32>,
    frame_index: Vec<i64>,
    episode_index: Vec<i64>,
    index: Vec<i64>,
    task_index: Vec<i64>,
    images: Vec<Vec<(Vec<u8>, String)>>,
    bytes: usize,
}

impl FrameColumns {
    fn new(cameras: usize) -> Self {
        FrameColumns {
            images: vec![Vec::new(); cameras],
            ..Default::default()
        }
    }

    fn is_empty(&self) -> bool {
        self.index.is_empty()
    }

    fn into_table(self, cameras: &[String]) -> Table {
        let mut t = Table::default();
        t.push(
            "observation.state",
            Values::F32Vec {
                width: 8,
                flat: self.state,
            },
        );
        t.push(
            "observation.joint_velocities",
            Values::F32Vec {
                width: 7,
                flat: self.velocities,
            },
        );
        t.push(
            "observation.ee_pose",
            Values::F32Vec {
                width: 7,
                flat: self.ee_pose,
            },
        );
        t.push(
            "action",
            Values::F32Vec {
                width: 8,
                flat: self.action,
            },
        );
        t.push(
            "action.keyframe",
            Values::F32Vec {
                width: 9,
                flat: self.keyframe_action,
            },
        );
        t.push("step_index", Values::I64(self.step_index));
        t.push("subtask_index", Values::I64(self.subtask_index));
        t.push("is_keyframe", Values::Bool(self.is_keyframe));
        for (cam, images) in cameras.iter().zip(self.images) {
            t.push(&format!("observation.images.{cam}"), Values::Image(images));
        }
        t.push("timestamp", Values::F32(self.timestamp));
        t.push("frame_index", Values::I64(self.frame_index));
        t.push("episode_index", Values::I64(self.episode_index));
        t.push("index", Values::I64(self.index));
        t.push("task_index", Values::I64(self.task_index));
        t
    }
}

/// `info.json`'s `features`, in the data files' column order.
fn features(cameras: &[String], height: u32, width: u32) -> serde_json::Map<String, Value> {
    let mut f = serde_json::Map::new();
    let vector = |n: usize, names: Value| json!({"dtype": "float32", "shape": [n], "names": names});
    let scalar = |dtype: &str| json!({"dtype": dtype, "shape": [1], "names": null});
    f.insert("observation.state".into(), vector(8, json!(STATE_NAMES)));
    f.insert(
        "observation.joint_velocities".into(),
        vector(7, json!(STATE_NAMES[..7])),
    );
    f.insert(
        "observation.ee_pose".into(),
        vector(7, json!(["x", "y", "z", "qx", "qy", "qz", "qw"])),
    );
    f.insert("action".into(), vector(8, json!(STATE_NAMES)));
    f.insert(
        "action.keyframe".into(),
        vector(
            9,
            json!([
                "x",
                "y",
                "z",
                "qx",
                "qy",
                "qz",
                "qw",
                "gripper_open",
                "ignore_collisions"
            ]),
        ),
    );
    f.insert("step_index".into(), scalar("int64"));
    f.insert("subtask_index".into(), scalar("int64"));
    f.insert("is_keyframe".into(), scalar("bool"));
    for cam in cameras {
        f.insert(
            format!("observation.images.{cam}"),
            json!({"dtype": "image", "shape": [height, width, 3], "names": ["height", "width", "channels"]}),
        );
    }
    f.insert("timestamp".into(), scalar("float32"));
    for k in ["frame_index", "episode_index", "index", "task_index"] {
        f.insert(k.into(), scalar("int64"));
    }
    f
}

/// The `huggingface` key of a parquet file's metadata: HF `datasets` features, so the
/// files load as typed columns (images as `Image`) without LeRobot too.
fn hf_features(features: &serde_json::Map<String, Value>) -> String {
    let hf: serde_json::Map<String, Value> = features
        .iter()
        .map(|(k, f)| {
            let dtype = f["dtype"].clone();
            let v = if dtype == "image" {
                json!({"_type": "Image"})
            } else if f["shape"] == json!([1]) {
                json!({"dtype": dtype, "_type": "Value"})
            } else {
                json!({"feature": {"dtype": dtype, "_type": "Value"}, "length": f["shape"][0], "_type": "List"})
            };
            (k.clone(), v)
        })
        .collect();
    json!({"info": {"features": hf}}).to_string()
}

/// A string-indexed table as pandas writes `DataFrame.to_parquet` with a named-less index
/// (`tasks.parquet`, `subtasks.parquet`: the string is the index, `<column>` its number).
fn write_index_table(path: &Path, column: &str, strings: &[String]) -> Result<()> {
    let mut t = Table::default();
    t.push(column, Values::I64((0..strings.len() as i64).collect()));
    t.push("__index_level_0__", Values::Str(strings.to_vec()));
    let pandas = json!({
        "index_columns": ["__index_level_0__"],
        "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode", "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": column, "field_name": column, "pandas_type": "int64", "numpy_type": "int64", "metadata": null},
            {"name": null, "field_name": "__index_level_0__", "pandas_type": "unicode", "numpy_type": "object", "metadata": null}
        ],
        "creator": {"library": "nrvlm-sim", "version": env!("CARGO_PKG_VERSION")},
        "pandas_version": "2.0.0"
    });
    write_table(path, &t, &[("pandas", pandas.to_string())])
}

fn write_table(path: &Path, table: &Table, metadata: &[(&str, String)]) -> Result<()> {
    create_parent(path)?;
    nrvlm_core::fs::write_atomic_via(path, |tmp| parquet::write(tmp, table, metadata))
}

/// Running min / max / mean / std / count of a vector feature (population std, as LeRobot).
struct Stats {
    min: Vec<f64>,
    max: Vec<f64>,
    sum: Vec<f64>,
    sq: Vec<f64>,
    count: u64,
}

impl Stats {
    fn new(n: usize) -> Self {
        Stats {
            min: vec![f64::INFINITY; n],
            max: vec![f64::NEG_INFINITY; n],
            sum: vec![0.0; n],
            sq: vec![0.0; n],
            count: 0,
        }
    }

    fn add(&mut self, v: &[f64]) {
        for (i, &x) in v.iter().enumerate() {
            self.min[i] = self.min[i].min(x);
            self.max[i] = self.max[i].max(x);
            self.sum[i] += x;
            self.sq[i] += x * x;
        }
        self.count += 1;
    }

    fn json(&self) -> Value {
        let n = self.count.max(1) as f64;
        let mean: Vec<f64> = self.sum.iter().map(|s| s / n).collect();
        let std: Vec<f64> = self
            .sq
            .iter()
            .zip(&mean)
            .map(|(q, m)| (q / n - m * m).max(0.0).sqrt())
            .collect();
        json!({"min": self.min, "max": self.max, "mean": mean, "std": std, "count": [self.count]})
    }
}

/// Writes the LeRobot dataset of `episodes` into `root`.
pub fn write(
    episodes: &[ExportEpisode],
    cameras: &[String],
    root: &Path,
    tick: &(dyn Fn() + Sync),
) -> Result<()> {
    let first = &episodes[0].episode.meta;
    let fps = (1.0 / first.control_dt).round();
    for ep in episodes {
        if ((1.0 / ep.episode.meta.control_dt).round() - fps).abs() > 0.0 {
            return Err(ExportError::Invalid(format!(
                "{}: control_dt {} differs from the first episode's {}; one LeRobot dataset has one fps",
                ep.episode.id, ep.episode.meta.control_dt, first.control_dt
            )));
        }
    }
    let (height, width) = first
        .cameras
        .first()
        .map_or((0, 0), |c| (c.intrinsics.height, c.intrinsics.width));
    let features = features(cameras, height, width);
    let hf = hf_features(&features);

    let mut tasks = Interned::default();
    let mut subtasks = Interned::default();
    let mut stat_names = [
        "observation.state",
        "observation.joint_velocities",
        "observation.ee_pose",
        "action",
        "action.keyframe",
    ]
    .map(|k| {
        (
            k,
            Stats::new(features[k]["shape"][0].as_u64().unwrap_or(0) as usize),
        )
    });
    let mut scalar_stats: BTreeMap<&str, Stats> = [
        "timestamp",
        "frame_index",
        "episode_index",
        "index",
        "task_index",
        "step_index",
        "subtask_index",
    ]
    .into_iter()
    .map(|k| (k, Stats::new(1)))
    .collect();

    let mut episode_rows: Vec<Value> = Vec::new();
    let mut cols = FrameColumns::new(cameras.len());
    let (mut chunk, mut file) = (0usize, 0usize);
    let mut global = 0i64;
    let mut splits: Vec<(String, usize, usize)> = Vec::new();
    let flush = |cols: FrameColumns, chunk: usize, file: usize| -> Result<()> {
        let path = root.join(format!("data/chunk-{chunk:03}/file-{file:03}.parquet"));
        write_table(&path, &cols.into_table(cameras), &[("huggingface", hf.clone())])
    };
    for (ei, ep) in episodes.iter().enumerate() {
        let m = &ep.episode.meta;
        match splits.last_mut() {
            Some((s, _, end)) if *s == m.split => *end = ei + 1,
            _ => splits.push((m.split.clone(), ei, ei + 1)),
        }
        let task_index = tasks.get(&m.description);
        let step_subtasks: Vec<i64> = ep.step_texts.iter().map(|t| subtasks.get(t)).collect();
        let from = global;
        for f in 0..m.frames {
            let r = &ep.low_dim[f];
            let state = state_of(ep, f);
            let next = state_of(ep, (f + 1).min(m.frames - 1));
            let step = ep.step_of_frame(f);
            let a = &m.steps[step].action;
            let mut ee = [0f64; 7];
            ee[..3].copy_from_slice(&r.gripper_pose.position);
            ee[3..].copy_from_slice(&r.gripper_pose.quaternion);
            let mut key = [0f64; 9];
            key[..3].copy_from_slice(&a.pose.position);
            key[3..7].copy_from_slice(&a.pose.quaternion);
            key[7] = f64::from(u8::from(a.gripper_open));
            key[8] = f64::from(u8::from(a.ignore_collisions));
            let as64 = |v: &[f32]| v.iter().map(|&x| f64::from(x)).collect::<Vec<_>>();
            // Stats are of the stored (f32) values.
            let ee32: Vec<f32> = ee.iter().map(|&x| x as f32).collect();
            let key32: Vec<f32> = key.iter().map(|&x| x as f32).collect();
            let vel32: Vec<f32> = r.joint_velocities.iter().map(|&x| x as f32).collect();
            for (name, st) in stat_names.iter_mut() {
                match *name {
                    "observation.state" => st.add(&as64(&state)),
                    "observation.joint_velocities" => st.add(&as64(&vel32)),
                    "observation.ee_pose" => st.add(&as64(&ee32)),
                    "action" => st.add(&as64(&next)),
                    _ => st.add(&as64(&key32)),
                }
            }
            let timestamp = (f as f64 / fps) as f32;
            for (k, v) in [
                ("timestamp", f64::from(timestamp)),
                ("frame_index", f as f64),
                ("episode_index", ei as f64),
                ("index", global as f64),
                ("task_index", task_index as f64),
                ("step_index", step as f64),
                ("subtask_index", step_subtasks[step] as f64),
            ] {
                scalar_stats.get_mut(k).expect("listed").add(&[v]);
            }
            cols.state.extend(state);
            cols.velocities.extend(vel32);
            cols.ee_pose.extend(ee32);
            cols.action.extend(next);
            cols.keyframe_action.extend(key32);
            cols.step_index.push(step as i64);
            cols.subtask_index.push(step_subtasks[step]);
            cols.is_keyframe.push(m.keyframes.contains(&f));
            cols.timestamp.push(timestamp);
            cols.frame_index.push(f as i64);
            cols.episode_index.push(ei as i64);
            cols.index.push(global);
            cols.task_index.push(task_index);
            for (ci, cam) in cameras.iter().enumerate() {
                let png = read_bytes(&image_path(&ep.episode.dir, cam, "rgb", f))?;
                cols.bytes += png.len();
                cols.images[ci].push((png, format!("frame-{f:06}.png")));
            }
            cols.bytes += 4 * (8 + 7 + 7 + 8 + 9) + 8 * 8;
            global += 1;
        }
        episode_rows.push(json!({
            "episode_index": ei,
            "tasks": [m.description],
            "length": m.frames,
            "data/chunk_index": chunk,
            "data/file_index": file,
            "dataset_from_index": from,
            "dataset_to_index": global,
            "meta/episodes/chunk_index": 0,
            "meta/episodes/file_index": 0,
            "nrvlm/episode": ep.episode.id,
            "nrvlm/split": m.split,
            "nrvlm/step_instructions": ep.step_texts,
            "nrvlm/step_start_frames": m.steps.iter().map(|s| s.start_frame).collect::<Vec<_>>(),
            "nrvlm/keyframes": m.keyframes,
        }));
        if cols.bytes >= DATA_FILE_MB << 20 {
            flush(
                std::mem::replace(&mut cols, FrameColumns::new(cameras.len())),
                chunk,
                file,
            )?;
            file += 1;
            if file == CHUNKS_SIZE {
                file = 0;
                chunk += 1;
            }
        }
        tick();
    }
    if !cols.is_empty() {
        flush(cols, chunk, file)?;
    }

    write_episodes(root, &episode_rows)?;
    write_index_table(&root.join("meta/tasks.parquet"), "task_index", &tasks.order)?;
    write_index_table(
        &root.join("meta/subtasks.parquet"),
        "subtask_index",
        &subtasks.order,
    )?;

    let mut stats = serde_json::Map::new();
    for (name, st) in &stat_names {
        stats.insert(name.to_string(), st.json());
    }
    for (name, st) in &scalar_stats {
        stats.insert(name.to_string(), st.json());
    }
    let total_frames = global as usize;
    let info = json!({
        "codebase_version": CODEBASE_VERSION,
        "robot_type": "franka_panda",
        "total_episodes": episodes.len(),
        "total_frames": total_frames,
        "total_tasks": tasks.order.len(),
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILE_MB,
        "video_files_size_in_mb": 200,
        "fps": fps as u64,
        "splits": splits.iter().map(|(s, a, b)| (s.clone(), json!(format!("{a}:{b}")))).collect::<serde_json::Map<_, _>>(),
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": null,
        "features": features,
    });
    let write_json =
        |rel: &str, v: &Value| write_file(&root.join(rel), nrvlm_core::cli::json_pretty(v).as_bytes());
    write_json("meta/info.json", &info)?;
    write_json("meta/stats.json", &Value::Object(stats))?;
    Ok(())
}

/// `meta/episodes/chunk-000/file-000.parquet`.
fn write_episodes(root: &Path, rows: &[Value]) -> Result<()> {
    let ints = |k: &str| Values::I64(rows.iter().map(|r| r[k].as_i64().unwrap_or(0)).collect());
    let strs = |k: &str| {
        Values::Str(
            rows.iter()
                .map(|r| r[k].as_str().unwrap_or("").to_string())
                .collect(),
        )
    };
    let lists = |k: &str| {
        Values::StrList(
            rows.iter()
                .map(|r| {
                    r[k].as_array()
                        .map(|a| a.iter().filter_map(|v| v.as_str().map(str::to_string)).collect())
                        .unwrap_or_default()
                })
                .collect(),
        )
    };
    let mut t = Table::default();
    t.push("episode_index", ints("episode_index"));
    t.push("tasks", lists("tasks"));
    t.push("length", ints("length"));
    for k in [
        "data/chunk_index",
        "data/file_index",
        "dataset_from_index",
        "dataset_to_index",
        "meta/episodes/chunk_index",
        "meta/episodes/file_index",
    ] {
        t.push(k, ints(k));
    }
    t.push("nrvlm/episode", strs("nrvlm/episode"));
    t.push("nrvlm/split", strs("nrvlm/split"));
    t.push("nrvlm/step_instructions", lists("nrvlm/step_instructions"));
    let int_lists = |k: &str| {
        Values::I64List(
            rows.iter()
                .map(|r| {
                    r[k].as_array()
                        .map(|a| a.iter().filter_map(Value::as_i64).collect())
                        .unwrap_or_default()
                })
                .collect(),
        )
    };
    t.push("nrvlm/step_start_frames", int_lists("nrvlm/step_start_frames"));
    t.push("nrvlm/keyframes", int_lists("nrvlm/keyframes"));
    write_table(&root.join("meta/episodes/chunk-000/file-000.parquet"), &t, &[])
}
