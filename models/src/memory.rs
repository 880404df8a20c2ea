//! The Multi-Modal Memory baseline: stored (instruction, observation, sub-goal) entries from
//! Goal Drift triplets (`training/coi_training/build_memory.py`). Retrieval: the stored
//! instruction closest to the query in text space, then among its entries the observation
//! closest to the current frame's embedding; its sub-goal embedding is returned.

use std::path::Path;

use candle_core::DType;

use crate::weights::{Checkpoint, WeightsError};

/// The memory, as unit vectors for cosine similarity.
#[derive(Debug)]
pub struct Memory {
    texts: Vec<Vec<f32>>,
    entry_text: Vec<usize>,
    obs: Vec<Vec<f32>>,
    goal: Vec<Vec<f32>>,
}

fn rows(ckpt: &Checkpoint, name: &str) -> Result<Vec<Vec<f32>>, WeightsError> {
    ckpt.get(name)?
        .to_dtype(DType::F32)
        .and_then(|t| t.to_vec2::<f32>())
        .map_err(|e| ckpt.model_error(e))
}

fn unit(mut v: Vec<f32>) -> Vec<f32> {
    let n = v.iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-12);
    v.iter_mut().for_each(|x| *x /= n);
    v
}

fn dot(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

impl Memory {
    /// Opens `memory.safetensors`, checking that its tables agree.
    pub fn open(path: &Path) -> Result<Self, WeightsError> {
        let ckpt = Checkpoint::open(path)?;
        let texts: Vec<Vec<f32>> = rows(&ckpt, "text")?.into_iter().map(unit).collect();
        let entry_text: Vec<usize> = ckpt
            .get("entry_text")?
            .to_vec1::<i64>()
            .map_err(|e| ckpt.model_error(e))?
            .into_iter()
            .map(|i| i as usize)
            .collect();
        let obs: Vec<Vec<f32>> = rows(&ckpt, "obs")?.into_iter().map(unit).collect();
        let goal = rows(&ckpt, "goal")?;
        let bad = |detail: String| WeightsError::Format {
            path: path.to_path_buf(),
            detail,
        };
        if obs.len() != entry_text.len() || goal.len() != entry_text.len() || obs.is_empty() {
            return Err(bad("obs, goal and entry_text differ in length".into()));
        }
        if entry_text.iter().any(|&i| i >= texts.len()) {
            return Err(bad("entry_text points past the stored texts".into()));
        }
        Ok(Self {
            texts,
            entry_text,
            obs,
            goal,
        })
    }

    /// Number of entries.
    pub fn len(&self) -> usize {
        self.entry_text.len()
    }

    /// Whether it is empty (never, once opened).
    pub fn is_empty(&self) -> bool {
        self.entry_text.is_empty()
    }

    /// The goal embedding for an instruction (its text embedding) and the current frame's
    /// embedding.
    pub fn retrieve(&self, text: &[f32], frame: &[f32]) -> &[f32] {
        let text = unit(text.to_vec());
        let frame = unit(frame.to_vec());
        let best_text = (0..self.texts.len())
            .max_by(|&a, &b| dot(&self.texts[a], &text).total_cmp(&dot(&self.texts[b], &text)))
            .unwrap_or(0);
        let best = (0..self.len())
            .filter(|&i| self.entry_text[i] == best_text)
            .max_by(|&a, &b| dot(&self.obs[a], &frame).total_cmp(&dot(&self.obs[b], &frame)))
            .unwrap_or(0);
        &self.goal[best]
    }
}
