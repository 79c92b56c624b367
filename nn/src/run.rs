//! A training run's folder, the same for every trainer (LeRobot's output dir, in small):
//!
//! ```text
//! <out>/config.json            the model's configuration (written by the trainer)
//! <out>/model.safetensors      the latest weights, for inference
//! <out>/train-log.jsonl        one line per logged step or epoch
//! <out>/checkpoint/model.safetensors, optimizer.safetensors (AdamW's moments)
//! <out>/checkpoint/state.json  what the checkpoint holds (steps done, the options)
//! ```
//!
//! A checkpoint is written whole into `checkpoint.new/` and then swapped in
//! (`checkpoint/` -> `checkpoint.old/`, `checkpoint.new/` -> `checkpoint/`), so a run killed
//! while checkpointing resumes from one checkpoint's weights, moments and state together,
//! never from weights a step ahead of their state. Resuming loads the weights and the
//! moments, so a resumed run's bytes equal an uninterrupted one's.

use std::path::{Path, PathBuf};

use candle_nn::VarMap;
use serde::de::DeserializeOwned;
use serde::Serialize;

use crate::error::{io, read_json, Result};
use crate::optim::AdamW;

const LOG: &str = "train-log.jsonl";
const STATE: &str = "state.json";
const WEIGHTS: &str = "model.safetensors";
const MOMENTS: &str = "optimizer.safetensors";
const CHECKPOINT: &str = "checkpoint";
/// The checkpoint being written; a leftover one is from a killed save and is discarded.
const CHECKPOINT_NEW: &str = "checkpoint.new";
/// The previous checkpoint while the new one is swapped in; restored if the swap was cut.
const CHECKPOINT_OLD: &str = "checkpoint.old";

#[derive(Clone, Debug)]
pub struct RunFolder {
    dir: PathBuf,
}

impl RunFolder {
    /// The run folder at `dir`, created (with its `checkpoint/`) if missing. A checkpoint
    /// save that was cut short is undone here: a half-written `checkpoint.new/` goes, and a
    /// swap cut between its two renames is finished or rolled back.
    pub fn open(dir: &Path) -> Result<RunFolder> {
        let run = RunFolder {
            dir: dir.to_path_buf(),
        };
        run.recover_checkpoint()?;
        let checkpoint = run.checkpoint_dir();
        std::fs::create_dir_all(&checkpoint).map_err(io(&checkpoint))?;
        Ok(run)
    }

    fn checkpoint_dir(&self) -> PathBuf {
        self.dir.join(CHECKPOINT)
    }

    /// Brings the folder back to exactly one whole checkpoint (or none) after a kill.
    fn recover_checkpoint(&self) -> Result<()> {
        let current = self.checkpoint_dir();
        let new = self.dir.join(CHECKPOINT_NEW);
        let old = self.dir.join(CHECKPOINT_OLD);
        // `state.json` is written last, so a folder that has it is a whole checkpoint.
        let whole = |d: &Path| d.join(STATE).is_file();
        if whole(&new) {
            // Killed after the new checkpoint was whole, before or during the swap: it is
            // the newest whole one, so finish the swap.
            remove_dir_if_any(&current)?;
            std::fs::rename(&new, &current).map_err(io(&current))?;
        } else if !whole(&current) && whole(&old) {
            // Killed with the previous checkpoint moved aside and no whole new one.
            remove_dir_if_any(&current)?;
            std::fs::rename(&old, &current).map_err(io(&current))?;
        }
        remove_dir_if_any(&new)?;
        remove_dir_if_any(&old)
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// A file of the folder.
    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    pub fn state_path(&self) -> PathBuf {
        self.checkpoint_dir().join(STATE)
    }

    /// The state of the last checkpoint, if the folder has one (the trainer checks that
    /// its options match before resuming).
    pub fn saved_state<S: DeserializeOwned>(&self) -> Result<Option<S>> {
        let path = self.state_path();
        if path.is_file() {
            Ok(Some(read_json(&path)?))
        } else {
            Ok(None)
        }
    }

    /// Saves the checkpoint (weights, moments, `state`) as one unit, then the latest weights
    /// for inference.
    pub fn save_checkpoint<S: Serialize>(&self, varmap: &VarMap, optimizer: &AdamW, state: &S) -> Result<()> {
        let current = self.checkpoint_dir();
        let new = self.dir.join(CHECKPOINT_NEW);
        let old = self.dir.join(CHECKPOINT_OLD);
        remove_dir_if_any(&new)?;
        std::fs::create_dir_all(&new).map_err(io(&new))?;
        save_weights(varmap, &new.join(WEIGHTS))?;
        optimizer.save(&new.join(MOMENTS))?;
        self.write_json(&format!("{CHECKPOINT_NEW}/{STATE}"), state)?;
        remove_dir_if_any(&old)?;
        if current.exists() {
            std::fs::rename(&current, &old).map_err(io(&current))?;
        }
        std::fs::rename(&new, &current).map_err(io(&current))?;
        remove_dir_if_any(&old)?;
        save_weights(varmap, &self.dir.join(WEIGHTS))
    }

    /// Loads the checkpoint's weights into `varmap` and its moments into `optimizer`, which
    /// has taken `steps` steps.
    pub fn load_checkpoint(&self, varmap: &mut VarMap, optimizer: &mut AdamW, steps: u64) -> Result<()> {
        let checkpoint = self.checkpoint_dir();
        varmap.load(checkpoint.join(WEIGHTS))?;
        optimizer.load(&checkpoint.join(MOMENTS), steps)
    }

    /// Writes `value` as pretty JSON with a final newline to the folder's file `name`
    /// (`config.json`, a checkpoint's `state.json`), atomically.
    pub fn write_json(&self, name: &str, value: &impl Serialize) -> Result<()> {
        Ok(nrvlm_core::fs::write_atomic(
            &self.dir.join(name),
            nrvlm_core::cli::json_pretty(value).as_bytes(),
        )?)
    }

    /// The log's lines that parse as `L`, in order (none when there is no log).
    pub fn read_log<L: DeserializeOwned>(&self) -> Result<Vec<L>> {
        let path = self.dir.join(LOG);
        if !path.is_file() {
            return Ok(Vec::new());
        }
        let text = std::fs::read_to_string(&path).map_err(io(&path))?;
        Ok(text
            .lines()
            .filter_map(|l| serde_json::from_str(l).ok())
            .collect())
    }

    /// Rewrites the log as `lines`.
    pub fn write_log<L: Serialize>(&self, lines: &[L]) -> Result<()> {
        let mut text = String::new();
        for l in lines {
            text.push_str(&serde_json::to_string(l).expect("a log line serialises"));
            text.push('\n');
        }
        Ok(nrvlm_core::fs::write_atomic(
            &self.dir.join(LOG),
            text.as_bytes(),
        )?)
    }

    /// Keeps the log's lines (as written) for which `keep` holds: on resume, the lines past
    /// the checkpoint go, to be made again.
    pub fn keep_log_lines(&self, keep: impl Fn(&str) -> bool) -> Result<()> {
        let path = self.dir.join(LOG);
        let text = if path.is_file() {
            std::fs::read_to_string(&path).map_err(io(&path))?
        } else {
            String::new()
        };
        let kept: String = text
            .lines()
            .filter(|l| keep(l))
            .map(|l| format!("{l}\n"))
            .collect();
        Ok(nrvlm_core::fs::write_atomic(&path, kept.as_bytes())?)
    }

    /// Appends one line to the log.
    pub fn append_log<L: Serialize>(&self, line: &L) -> Result<()> {
        let path = self.dir.join(LOG);
        let mut text = if path.is_file() {
            std::fs::read_to_string(&path).map_err(io(&path))?
        } else {
            String::new()
        };
        let json = serde_json::to_string(line).expect("a log line serialises");
        tracing::info!(run = %self.dir.display(), "{json}");
        text.push_str(&json);
        text.push('\n');
        Ok(nrvlm_core::fs::write_atomic(&path, text.as_bytes())?)
    }
}

fn remove_dir_if_any(dir: &Path) -> Result<()> {
    match std::fs::remove_dir_all(dir) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(io(dir)(e).into()),
        _ => Ok(()),
    }
}

/// Saves every variable of `varmap` as safetensors, atomically.
pub fn save_weights(varmap: &VarMap, path: &Path) -> Result<()> {
    nrvlm_core::fs::write_atomic_via(path, |tmp| -> Result<()> { Ok(varmap.save(tmp)?) })
}

/// Saves named tensors as safetensors, atomically.
pub fn save_tensors(
    tensors: &std::collections::HashMap<String, candle_core::Tensor>,
    path: &Path,
) -> Result<()> {
    nrvlm_core::fs::write_atomic_via(path, |tmp| -> Result<()> {
        Ok(candle_core::safetensors::save(tensors, tmp)?)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device, Tensor};
    use candle_nn::VarBuilder;

    #[derive(serde::Serialize, serde::Deserialize, PartialEq, Debug)]
    struct State {
        steps: u64,
    }

    #[test]
    fn a_checkpoint_round_trips_and_the_log_keeps_what_it_is_told() {
        let dir = tempfile::tempdir().unwrap();
        let run = RunFolder::open(&dir.path().join("run")).unwrap();
        assert_eq!(run.saved_state::<State>().unwrap(), None);
        let mut varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let w = vb.get((2, 2), "w").unwrap();
        crate::init::init_varmap(&varmap, 1).unwrap();
        let mut optim = AdamW::new(&varmap, 0.1).unwrap();
        optim
            .backward_step(&(w.sum_all().unwrap() * 1.0).unwrap())
            .unwrap();
        run.save_checkpoint(&varmap, &optim, &State { steps: 1 }).unwrap();
        assert_eq!(run.saved_state::<State>().unwrap(), Some(State { steps: 1 }));
        let saved: Vec<f32> = w.flatten_all().unwrap().to_vec1().unwrap();
        varmap.data().lock().unwrap()["w"]
            .set(&Tensor::zeros((2, 2), DType::F32, &Device::Cpu).unwrap())
            .unwrap();
        run.load_checkpoint(&mut varmap, &mut optim, 1).unwrap();
        let w = varmap.data().lock().unwrap()["w"].as_tensor().clone();
        assert_eq!(w.flatten_all().unwrap().to_vec1::<f32>().unwrap(), saved);
        assert!(run.path("model.safetensors").is_file());

        run.append_log(&State { steps: 1 }).unwrap();
        run.append_log(&State { steps: 2 }).unwrap();
        run.keep_log_lines(|l| serde_json::from_str::<State>(l).is_ok_and(|s| s.steps <= 1))
            .unwrap();
        assert_eq!(run.read_log::<State>().unwrap(), vec![State { steps: 1 }]);
    }

    fn checkpoint_steps(dir: &Path) -> Option<u64> {
        RunFolder::open(dir)
            .unwrap()
            .saved_state::<State>()
            .unwrap()
            .map(|s| s.steps)
    }

    #[test]
    fn a_checkpoint_save_cut_short_leaves_one_whole_checkpoint() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("run");
        let run = RunFolder::open(&out).unwrap();
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        vb.get((2, 2), "w").unwrap();
        let optim = AdamW::new(&varmap, 0.1).unwrap();
        run.save_checkpoint(&varmap, &optim, &State { steps: 100 })
            .unwrap();
        run.save_checkpoint(&varmap, &optim, &State { steps: 200 })
            .unwrap();
        assert_eq!(checkpoint_steps(&out), Some(200));
        let names = |d: &Path| {
            let mut n: Vec<String> = std::fs::read_dir(d)
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect();
            n.sort();
            n
        };
        assert_eq!(names(&out), ["checkpoint", "model.safetensors"]);

        // Killed while writing the new checkpoint: its half goes, the old one stays.
        let new = out.join(CHECKPOINT_NEW);
        std::fs::create_dir_all(&new).unwrap();
        std::fs::copy(out.join(WEIGHTS), new.join(WEIGHTS)).unwrap();
        assert_eq!(checkpoint_steps(&out), Some(200));
        assert!(!new.exists());

        // Killed between the swap's two renames: the whole new checkpoint is taken.
        let current = out.join(CHECKPOINT);
        let old = out.join(CHECKPOINT_OLD);
        std::fs::create_dir_all(&new).unwrap();
        for f in [WEIGHTS, MOMENTS] {
            std::fs::copy(current.join(f), new.join(f)).unwrap();
        }
        std::fs::write(new.join(STATE), r#"{"steps": 300}"#).unwrap();
        std::fs::rename(&current, &old).unwrap();
        assert_eq!(checkpoint_steps(&out), Some(300));
        assert_eq!(names(&out), ["checkpoint", "model.safetensors"]);
        assert_eq!(names(&current), [WEIGHTS, MOMENTS, STATE]);

        // Killed with the old checkpoint moved aside and no whole new one: roll back.
        std::fs::rename(&current, &old).unwrap();
        std::fs::create_dir_all(&current).unwrap();
        assert_eq!(checkpoint_steps(&out), Some(300));
        assert!(!old.exists());
    }
}
