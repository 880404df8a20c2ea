//! PolicyNet π(action | frame, goal map) and its goal encoder φ, fused on Crafter's tile grid.
//!
//! Mirrors the `tile` design of `training/coi_training/policy_net.py` name for name:
//! `frame_encoder.{patch,mix}`, `goal_encoder.{patch,mix}`, `trunk.conv.{0,1,2}`,
//! `head.{fc1,fc2}`. A frame is a 9×9 grid of 7-px tiles (row and column 63 are black), so the
//! 7×7 stride-7 `patch` convolution is one matrix product over the tiles. Everything after it
//! runs channel-last (`[B, 81, C]`), each 3×3 convolution as gathered neighbours times a weight
//! matrix reordered once at load; every gather is one `index_select` over a table built at load,
//! which is what keeps a step well under the per-frame budget at batch 1.
//!
//! The goal is a `goal_channels × 9 × 9` map, flattened channel-major (PyTorch's NCHW order) to
//! `goal_dim` floats; a zero map means "no goal" (the unconditional policy).

use candle_core::{D, DType, Device, Module, Result, Tensor};
use candle_nn::{Linear, VarBuilder, linear};
use serde::{Deserialize, Serialize};

use crate::tiles::{GRID, TILE, TILES as CELLS};
pub use coi_protocol::payload::NUM_ACTIONS;

/// Side of the map after the stride-2 convolution (9 → 5).
const GRID_OUT: usize = GRID.div_ceil(2);

/// Sizes of the network (`policy_net.json`'s `config`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PolicyNetConfig {
    /// Fusion design; this model implements `tile` (the other trained designs are only compared
    /// in the model card).
    pub fusion: String,
    /// Frame feature channels per tile.
    pub width: usize,
    /// Channels of the goal map.
    pub goal_channels: usize,
    /// Channels after the fusion.
    pub trunk: usize,
    /// Hidden size of the action head.
    pub hidden: usize,
    /// Earlier frames stacked after the current one; this model implements 0 (the trainer's
    /// `--history 1` was measured and not adopted, see the model card).
    #[serde(default)]
    pub history: usize,
}

impl PolicyNetConfig {
    /// Floats of a goal: the flattened goal map.
    pub fn goal_dim(&self) -> usize {
        self.goal_channels * CELLS
    }
}

/// A convolution as a matrix product over gathered inputs: `[N, K] · weight [K, out] + bias`.
#[derive(Debug)]
struct MatConv {
    weight: Tensor,
    bias: Tensor,
}

impl MatConv {
    /// Loads a PyTorch `[out, in, k, k]` kernel, reordered to rows `(ky, kx, in)`: the order in
    /// which [`Gathers`] lays out its columns.
    fn load(vb: VarBuilder, c_in: usize, c_out: usize, k: usize) -> Result<Self> {
        let w = vb.get((c_out, c_in, k, k), "weight")?;
        let weight = w
            .permute((2, 3, 1, 0))?
            .reshape((k * k * c_in, c_out))?
            .contiguous()?;
        Ok(Self {
            weight,
            bias: vb.get(c_out, "bias")?,
        })
    }

    /// `[B, N, K]` → `[B, N, out]`, as one `[B·N, K]` product (a broadcast product would copy
    /// the weight per batch row).
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (b, n, k) = x.dims3()?;
        x.reshape((b * n, k))?
            .matmul(&self.weight)?
            .broadcast_add(&self.bias)?
            .reshape((b, n, ()))
    }
}

/// Gather tables, built once at load: every reordering of the forward pass is one
/// `index_select` of contiguous rows (candle's strided copies of permuted views cost as much as
/// all the matrix products together at these sizes).
#[derive(Debug)]
struct Gathers {
    /// Into a flat `[64·64·3]` frame: each tile's pixels in (y, x, channel) order.
    patches: Tensor,
    /// Into `[82, C]` (the 81 cells and a zero row): each cell's 3×3 neighbourhood in (ky, kx)
    /// order, the zero row outside the grid.
    neighbours: Tensor,
    /// The same for the 5×5 cells the stride-2 convolution is centred on.
    strided: Tensor,
}

impl Gathers {
    fn new() -> Result<Self> {
        let side = 64;
        let patches: Vec<u32> = (0..CELLS)
            .flat_map(|cell| {
                let (ty, tx) = (cell / GRID, cell % GRID);
                (0..TILE * TILE * 3).map(move |k| {
                    let (y, x, c) = (k / (TILE * 3), k / 3 % TILE, k % 3);
                    (((ty * TILE + y) * side + tx * TILE + x) * 3 + c) as u32
                })
            })
            .collect();
        let around = |cell: usize| {
            let (cy, cx) = ((cell / GRID) as isize, (cell % GRID) as isize);
            (0..9).map(move |k| {
                let (y, x) = (cy + k / 3 - 1, cx + k % 3 - 1);
                let inside = (0..GRID as isize).contains(&y) && (0..GRID as isize).contains(&x);
                if inside {
                    (y * GRID as isize + x) as u32
                } else {
                    CELLS as u32
                }
            })
        };
        let neighbours: Vec<u32> = (0..CELLS).flat_map(around).collect();
        let strided: Vec<u32> = (0..GRID_OUT)
            .flat_map(|y| (0..GRID_OUT).map(move |x| 2 * y * GRID + 2 * x))
            .flat_map(around)
            .collect();
        let cpu = &Device::Cpu;
        Ok(Self {
            patches: Tensor::new(patches.as_slice(), cpu)?,
            neighbours: Tensor::new(neighbours.as_slice(), cpu)?,
            strided: Tensor::new(strided.as_slice(), cpu)?,
        })
    }

    /// uint8 `[B, 64, 64, 3]` → f32 `[B, 81, 147]` in 0–255 (the `patch` weights carry the
    /// 1/255).
    fn patches(&self, frames: &Tensor) -> Result<Tensor> {
        let b = frames.dim(0)?;
        frames
            .flatten_from(1)?
            .index_select(&self.patches, 1)?
            .to_dtype(DType::F32)?
            .reshape((b, CELLS, TILE * TILE * 3))
    }

    /// `[B, 81, C]` → `[B, N, 9·C]`: the 3×3 neighbourhoods of the cells `index` names.
    fn around(x: &Tensor, index: &Tensor) -> Result<Tensor> {
        let (b, _, c) = x.dims3()?;
        let padded = Tensor::cat(&[x, &Tensor::zeros((b, 1, c), x.dtype(), x.device())?], 1)?;
        let n = index.dim(0)? / 9;
        padded.index_select(index, 1)?.reshape((b, n, 9 * c))
    }
}

#[derive(Debug)]
struct TileEncoder {
    patch: MatConv,
    mix: MatConv,
    relu_out: bool,
}

impl TileEncoder {
    fn load(vb: VarBuilder, width: usize, out: usize, relu_out: bool) -> Result<Self> {
        let mut patch = MatConv::load(vb.pp("patch"), 3, width, TILE)?;
        // The frame is read as 0–255: the scaling to 0–1 moves into the weight, once.
        patch.weight = (patch.weight / 255.0)?;
        Ok(Self {
            patch,
            mix: MatConv::load(vb.pp("mix"), width, out, 1)?,
            relu_out,
        })
    }

    /// uint8 frames → `[B, 81, out]`.
    fn forward(&self, frames: &Tensor, gathers: &Gathers) -> Result<Tensor> {
        let x = self
            .mix
            .forward(&self.patch.forward(&gathers.patches(frames)?)?.relu()?)?;
        if self.relu_out { x.relu() } else { Ok(x) }
    }
}

/// The PolicyNet with its goal encoder.
#[derive(Debug)]
pub struct PolicyNet {
    frame_encoder: TileEncoder,
    goal_encoder: TileEncoder,
    trunk: [MatConv; 3],
    gathers: Gathers,
    fc1: Linear,
    fc2: Linear,
    cfg: PolicyNetConfig,
}

impl PolicyNet {
    /// Builds the network from `vb` (paths as in the PyTorch module).
    pub fn load(vb: VarBuilder, cfg: &PolicyNetConfig) -> Result<Self> {
        if cfg.fusion != "tile" {
            candle_core::bail!(
                "fusion {:?}: the Rust PolicyNet implements only \"tile\"",
                cfg.fusion
            );
        }
        if cfg.history != 0 {
            candle_core::bail!(
                "history {}: the Rust PolicyNet sees the current frame only",
                cfg.history
            );
        }
        let trunk_vb = vb.pp("trunk").pp("conv");
        let fused = cfg.width + cfg.goal_channels;
        let trunk = [
            MatConv::load(trunk_vb.pp(0), fused, cfg.trunk, 3)?,
            MatConv::load(trunk_vb.pp(1), cfg.trunk, cfg.trunk, 3)?,
            MatConv::load(trunk_vb.pp(2), cfg.trunk, cfg.trunk, 3)?,
        ];
        // PyTorch flattens [trunk, 5, 5] channel-major; reorder fc1's columns to cell-major once.
        let flat = cfg.trunk * GRID_OUT * GRID_OUT;
        let head_vb = vb.pp("head").pp("fc1");
        let w1 = head_vb
            .get((cfg.hidden, flat), "weight")?
            .reshape((cfg.hidden, cfg.trunk, GRID_OUT * GRID_OUT))?
            .transpose(1, 2)?
            .reshape((cfg.hidden, flat))?
            .contiguous()?;
        let fc1 = Linear::new(w1, Some(head_vb.get(cfg.hidden, "bias")?));
        Ok(Self {
            frame_encoder: TileEncoder::load(vb.pp("frame_encoder"), cfg.width, cfg.width, true)?,
            goal_encoder: TileEncoder::load(
                vb.pp("goal_encoder"),
                cfg.width,
                cfg.goal_channels,
                false,
            )?,
            trunk,
            gathers: Gathers::new()?,
            fc1,
            fc2: linear(cfg.hidden, NUM_ACTIONS, vb.pp("head").pp("fc2"))?,
            cfg: cfg.clone(),
        })
    }

    /// Its sizes.
    pub fn config(&self) -> &PolicyNetConfig {
        &self.cfg
    }

    /// φ(goal frame) → `[B, goal_dim]`, the goal map flattened channel-major: made once per
    /// goal, used for every frame until the next, so it does not see the frame being acted on.
    pub fn embed_goal(&self, goal: &Tensor) -> Result<Tensor> {
        let map = self.goal_encoder.forward(goal, &self.gathers)?; // [B, 81, C]
        map.transpose(1, 2)?.flatten_from(1)?.contiguous()
    }

    /// Action logits `[B, 17]` for frames and flat goal maps (zeros: no goal).
    pub fn forward(&self, obs: &Tensor, goal: &Tensor) -> Result<Tensor> {
        self.act(&self.frame_encoder.forward(obs, &self.gathers)?, goal)
    }

    /// Logits from frame features `[B, 81, width]` and flat goal maps `[B, goal_dim]`.
    fn act(&self, features: &Tensor, goal: &Tensor) -> Result<Tensor> {
        let b = features.dim(0)?;
        let goal = goal
            .reshape((b, self.cfg.goal_channels, CELLS))?
            .transpose(1, 2)?;
        let mut x = Tensor::cat(&[features, &goal.contiguous()?], D::Minus1)?;
        let (all, strided) = (&self.gathers.neighbours, &self.gathers.strided);
        x = self.trunk[0].forward(&Gathers::around(&x, all)?)?.relu()?;
        x = self.trunk[1].forward(&Gathers::around(&x, all)?)?.relu()?;
        x = self.trunk[2]
            .forward(&Gathers::around(&x, strided)?)?
            .relu()?;
        let x = self.fc1.forward(&x.flatten_from(1)?)?.relu()?;
        self.fc2.forward(&x)
    }

    /// Classifier-free guidance: uncond + scale · (cond − uncond). The frame is encoded once;
    /// the fused trunk runs on the goal and on no goal as one batch.
    pub fn guided(&self, obs: &Tensor, goal: &Tensor, scale: f64) -> Result<Tensor> {
        let features = self.frame_encoder.forward(obs, &self.gathers)?;
        if scale == 1.0 {
            return self.act(&features, goal);
        }
        let b = features.dim(0)?;
        let both = self.act(
            &Tensor::cat(&[&features, &features], 0)?,
            &Tensor::cat(&[goal, &goal.zeros_like()?], 0)?,
        )?;
        let (cond, uncond) = (both.narrow(0, 0, b)?, both.narrow(0, b, b)?);
        (&uncond + ((cond - &uncond)? * scale)?)?.contiguous()
    }
}

impl PolicyNet {
    /// Opens the checkpoint at `path` (config from the `.json` beside it), refusing a bad one.
    pub fn open(path: &std::path::Path) -> std::result::Result<Self, crate::WeightsError> {
        let ckpt = crate::Checkpoint::open(path)?;
        let cfg: PolicyNetConfig = ckpt.config()?;
        Self::load(ckpt.var_builder(), &cfg).map_err(|e| ckpt.model_error(e))
    }
}
