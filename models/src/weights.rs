//! Opening a checkpoint: a `.safetensors` file and its `.json` config beside it.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use serde::de::DeserializeOwned;

/// Why a checkpoint was refused. Every variant names the file; tensor problems name the tensor.
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    /// The file is missing or unreadable.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Not a valid safetensors file (truncated, bad header) or a bad config.
    #[error("{path}: {detail}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
    /// A tensor holds NaN or infinity.
    #[error("{path}: tensor {tensor} holds non-finite values")]
    NotFinite {
        /// The file.
        path: PathBuf,
        /// The tensor.
        tensor: String,
    },
    /// The model could not be built from the tensors (a tensor missing or of the wrong
    /// shape; candle's message names it).
    #[error("{path}: {detail}")]
    Model {
        /// The file.
        path: PathBuf,
        /// candle's message.
        detail: String,
    },
}

/// A checked checkpoint: every tensor is finite.
#[derive(Debug)]
pub struct Checkpoint {
    /// The `.safetensors` file.
    pub path: PathBuf,
    tensors: HashMap<String, Tensor>,
}

impl Checkpoint {
    /// Reads and checks `path` on the CPU.
    pub fn open(path: &Path) -> Result<Self, WeightsError> {
        let bytes = std::fs::read(path).map_err(|source| WeightsError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let tensors = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu).map_err(|e| {
            WeightsError::Format {
                path: path.to_path_buf(),
                detail: format!("not a valid safetensors file: {e}"),
            }
        })?;
        for (name, t) in &tensors {
            if !all_finite(t) {
                return Err(WeightsError::NotFinite {
                    path: path.to_path_buf(),
                    tensor: name.clone(),
                });
            }
        }
        Ok(Self {
            path: path.to_path_buf(),
            tensors,
        })
    }

    /// A VarBuilder over the tensors (f32, CPU).
    pub fn var_builder(&self) -> VarBuilder<'static> {
        VarBuilder::from_tensors(self.tensors.clone(), DType::F32, &Device::Cpu)
    }

    /// A tensor by name.
    pub fn get(&self, name: &str) -> Result<&Tensor, WeightsError> {
        self.tensors.get(name).ok_or_else(|| WeightsError::Model {
            path: self.path.clone(),
            detail: format!("no tensor {name}"),
        })
    }

    /// Wraps a model-building error with the file.
    pub fn model_error(&self, e: candle_core::Error) -> WeightsError {
        WeightsError::Model {
            path: self.path.clone(),
            detail: e.to_string(),
        }
    }

    /// The model config from the `.json` beside the weights (its `config` field).
    pub fn config<C: DeserializeOwned>(&self) -> Result<C, WeightsError> {
        let path = self.path.with_extension("json");
        let bytes = std::fs::read(&path).map_err(|source| WeightsError::Io {
            path: path.clone(),
            source,
        })?;
        #[derive(serde::Deserialize)]
        struct Card<C> {
            config: C,
        }
        let card: Card<C> = serde_json::from_slice(&bytes).map_err(|e| WeightsError::Format {
            path: path.clone(),
            detail: format!("bad model config: {e}"),
        })?;
        Ok(card.config)
    }
}

fn all_finite(t: &Tensor) -> bool {
    let Ok(flat) = t.to_dtype(DType::F32).and_then(|t| t.flatten_all()) else {
        return false;
    };
    flat.to_vec1::<f32>()
        .map(|v| v.iter().all(|x| x.is_finite()))
        .unwrap_or(false)
}
