//! Where a model runs: `--device cpu|cuda[:i]|metal[:i]` and `--dtype f32|bf16|f16`.
//!
//! The default build is CPU-only; the cargo features `cuda`, `cudnn`, `metal`, `mkl` and
//! `accelerate` (forwarded to candle by every crate up to the umbrella, as candle's own
//! examples do) build the other devices and faster CPU kernels in. A device this build
//! lacks is one error line naming the feature to build with.

use candle_core::{DType, Device};

use crate::error::{NnError, Result};

/// Runs candle's CPU element-wise and reduction kernels on the thread that calls them
/// (`CANDLE_NUM_THREADS=1`) unless the user set `CANDLE_NUM_THREADS`. The policy's
/// trainers split each batch into shards on their own threads and its evaluation rolls
/// episodes out in parallel; candle's kernel pool (one spinning worker per extra core,
/// one caller at a time) then fought them for the cores: on this 2-core machine PerAct
/// trained at 21 samples/s without it against 15 with it, I-BC + F at 22 against 19
/// (`nrvlm-policy bench`, README), with the same bytes (`tests/threads.rs`). Matrix
/// products keep their own threads. Call it first thing in `main`, before any thread
/// starts; candle reads the variable once, when its pool is first used.
pub fn ops_on_calling_thread() {
    if std::env::var_os("CANDLE_NUM_THREADS").is_none() {
        std::env::set_var("CANDLE_NUM_THREADS", "1");
    }
}

/// A device and the dtype weights and activations take on it.
#[derive(Clone, Debug)]
pub struct Placement {
    pub device: Device,
    pub dtype: DType,
    /// As the user wrote it, for meta files (`cpu`, `cuda:0`, ...).
    pub device_name: String,
}

impl Default for Placement {
    fn default() -> Self {
        Placement {
            device: Device::Cpu,
            dtype: DType::F32,
            device_name: "cpu".into(),
        }
    }
}

impl Placement {
    /// Parses `--device` and `--dtype`.
    pub fn parse(device: &str, dtype: &str) -> Result<Placement> {
        Ok(Placement {
            device: parse_device(device)?,
            dtype: parse_dtype(dtype)?,
            device_name: device.to_string(),
        })
    }

    pub fn is_cpu_f32(&self) -> bool {
        self.device.is_cpu() && self.dtype == DType::F32
    }
}

/// `cpu`, `cuda`, `cuda:I`, `metal`, `metal:I`.
pub fn parse_device(s: &str) -> Result<Device> {
    let (kind, index) = match s.split_once(':') {
        Some((k, i)) => (
            k,
            i.parse::<usize>()
                .map_err(|_| NnError::Invalid(format!("--device {s}: '{i}' is not a device index")))?,
        ),
        None => (s, 0),
    };
    let missing = |feature: &str| {
        NnError::Invalid(format!(
            "--device {s}: this build has no {kind} support; build with `--features {feature}` (see the README)"
        ))
    };
    match kind {
        "cpu" if !s.contains(':') => Ok(Device::Cpu),
        "cuda" => {
            if !candle_core::utils::cuda_is_available() {
                return Err(missing("cuda"));
            }
            Device::new_cuda(index)
                .map_err(|e| NnError::Invalid(format!("--device {s}: {}", crate::candle_message(&e))))
        }
        "metal" => {
            if !candle_core::utils::metal_is_available() {
                return Err(missing("metal"));
            }
            Device::new_metal(index)
                .map_err(|e| NnError::Invalid(format!("--device {s}: {}", crate::candle_message(&e))))
        }
        _ => Err(NnError::Invalid(format!(
            "--device {s}: expected cpu, cuda, cuda:I, metal or metal:I"
        ))),
    }
}

/// `f32`, `bf16`, `f16`.
pub fn parse_dtype(s: &str) -> Result<DType> {
    match s {
        "f32" => Ok(DType::F32),
        "bf16" => Ok(DType::BF16),
        "f16" => Ok(DType::F16),
        _ => Err(NnError::Invalid(format!(
            "--dtype {s}: expected f32, bf16 or f16"
        ))),
    }
}

/// The name `--dtype` takes for a dtype.
pub fn dtype_name(d: DType) -> &'static str {
    match d {
        DType::BF16 => "bf16",
        DType::F16 => "f16",
        _ => "f32",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn devices_and_dtypes_parse_or_say_what_is_missing() {
        assert!(parse_device("cpu").unwrap().is_cpu());
        assert_eq!(parse_dtype("bf16").unwrap(), DType::BF16);
        assert!(parse_dtype("f64")
            .unwrap_err()
            .to_string()
            .contains("f32, bf16 or f16"));
        assert!(parse_device("tpu")
            .unwrap_err()
            .to_string()
            .contains("expected cpu"));
        assert!(parse_device("cuda:x")
            .unwrap_err()
            .to_string()
            .contains("not a device index"));
        if !candle_core::utils::cuda_is_available() {
            let e = parse_device("cuda:1").unwrap_err().to_string();
            assert!(e.contains("--features cuda"), "{e}");
        }
        if !candle_core::utils::metal_is_available() {
            assert!(parse_device("metal")
                .unwrap_err()
                .to_string()
                .contains("--features metal"));
        }
    }
}
