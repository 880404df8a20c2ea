//! The `coi` Imaginator: absorbing-state discrete diffusion over Crafter's tile tokens
//! ([`crate::tiles`]). Mirrors `training/coi_training/imaginator.py` name for name:
//!
//! - `motion`: instruction tokens (`text.proj` of the MiniLM sentence embedding, or with
//!   [`TextConditioning::GoalQueries`] learned queries over its token states; `text.null`
//!   when dropped), the horizon k (`horizon`: how many steps ahead), whether the instruction
//!   is followed (`instructed`; the runtime always imagines as instructed), two query tokens and
//!   the current frame's 81 tokens through `blocks`; the queries give the view's displacement (`shift`, one class per (dx, dy)) and the sub-goal's
//!   inventory (`inventory`, a count 0–9 per item).
//! - `painter`: the current world view shifted by that displacement is the canvas; starting
//!   fully masked, it reveals the most confident world tiles over a few rounds (MaskGIT's cosine
//!   schedule), with the paper's dual classifier-free guidance on text and image.
//!
//! Decoding is deterministic (argmax, ties to the lower index), so a Rust imagination equals
//! PyTorch's for the same inputs (golden vectors).

use candle_core::{DType, Device, IndexOp, Module, Result, Tensor};
use candle_nn::{Embedding, LayerNorm, Linear, VarBuilder, embedding, layer_norm, linear};
use serde::{Deserialize, Serialize};

use crate::tiles::{COUNTS, GRID, INVENTORY_ITEMS, TILES, WORLD_ROWS, WORLD_TILES};

const QUERIES: usize = 2;

/// Sizes of the Imaginator (`imaginator.json`'s `config`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ImaginatorConfig {
    /// Tokenizer codebook size.
    pub codes: usize,
    /// Token width.
    pub dim: usize,
    /// Attention heads.
    pub heads: usize,
    /// Blocks of `motion`.
    pub motion_layers: usize,
    /// Blocks of `painter`.
    pub painter_layers: usize,
    /// Hidden width of each block's MLP.
    pub mlp: usize,
    /// Sentence embedding size (MiniLM: 384).
    pub text_dim: usize,
    /// Tokens the instruction becomes.
    pub text_tokens: usize,
    /// Largest |dx|, |dy| of the displacement classes.
    pub max_shift: usize,
    /// Largest horizon k (steps ahead) the `horizon` embedding knows.
    pub max_horizon: usize,
    /// How the instruction becomes its `text_tokens` tokens (cards from before the choice
    /// have none: `sentence`).
    #[serde(default)]
    pub text_conditioning: TextConditioning,
}

/// How the Imaginator reads the instruction.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TextConditioning {
    /// MiniLM's sentence embedding `[text_dim]`, projected to the tokens (`text.proj`).
    #[default]
    Sentence,
    /// MiniLM's token states `[tokens, text_dim]` (zero rows pad), read by `text_tokens`
    /// learned goal queries in one cross-attention block (`text.queries`, `text.attn`, …).
    GoalQueries,
}

impl ImaginatorConfig {
    fn mask_id(&self) -> u32 {
        self.codes as u32
    }
    fn unknown_id(&self) -> u32 {
        self.codes as u32
    }
    fn null_id(&self) -> u32 {
        self.codes as u32 + 1
    }
    fn side(&self) -> usize {
        2 * self.max_shift + 1
    }
}

#[derive(Debug)]
struct Block {
    heads: usize,
    norm1: LayerNorm,
    qkv: Linear,
    out: Linear,
    norm2: LayerNorm,
    fc1: Linear,
    fc2: Linear,
}

impl Block {
    fn load(vb: VarBuilder, cfg: &ImaginatorConfig) -> Result<Self> {
        let d = cfg.dim;
        Ok(Self {
            heads: cfg.heads,
            norm1: layer_norm(d, 1e-5, vb.pp("norm1"))?,
            qkv: linear(d, 3 * d, vb.pp("attn").pp("qkv"))?,
            out: linear(d, d, vb.pp("attn").pp("out"))?,
            norm2: layer_norm(d, 1e-5, vb.pp("norm2"))?,
            fc1: linear(d, cfg.mlp, vb.pp("mlp").pp("fc1"))?,
            fc2: linear(cfg.mlp, d, vb.pp("mlp").pp("fc2"))?,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (b, n, d) = x.dims3()?;
        let dh = d / self.heads;
        let qkv = self
            .qkv
            .forward(&self.norm1.forward(x)?)?
            .reshape((b, n, 3, self.heads, dh))?
            .permute((2, 0, 3, 1, 4))?;
        let (q, k, v) = (
            qkv.i(0)?.contiguous()?,
            qkv.i(1)?.contiguous()?,
            qkv.i(2)?.contiguous()?,
        );
        let att = (q.matmul(&k.t()?.contiguous()?)? / (dh as f64).sqrt())?;
        let att = candle_nn::ops::softmax_last_dim(&att)?;
        let h = att.matmul(&v)?.transpose(1, 2)?.reshape((b, n, d))?;
        let x = (x + self.out.forward(&h)?)?;
        let m = self
            .fc2
            .forward(&self.fc1.forward(&self.norm2.forward(&x)?)?.gelu_erf()?)?;
        x + m
    }
}

fn blocks(vb: VarBuilder, cfg: &ImaginatorConfig, n: usize) -> Result<Vec<Block>> {
    (0..n)
        .map(|i| Block::load(vb.pp("blocks").pp(i), cfg))
        .collect()
}

/// Instruction → `text_tokens` tokens; the learned `null` when the text is dropped.
#[derive(Debug)]
struct Text {
    read: TextReader,
    null: Tensor,
}

#[derive(Debug)]
enum TextReader {
    Sentence {
        proj: Linear,
        tokens: usize,
        dim: usize,
    },
    GoalQueries(GoalQueries),
}

impl Text {
    fn load(vb: VarBuilder, cfg: &ImaginatorConfig) -> Result<Self> {
        let read = match cfg.text_conditioning {
            TextConditioning::Sentence => TextReader::Sentence {
                proj: linear(cfg.text_dim, cfg.text_tokens * cfg.dim, vb.pp("proj"))?,
                tokens: cfg.text_tokens,
                dim: cfg.dim,
            },
            TextConditioning::GoalQueries => TextReader::GoalQueries(GoalQueries::load(&vb, cfg)?),
        };
        Ok(Self {
            read,
            null: vb.get((cfg.text_tokens, cfg.dim), "null")?,
        })
    }

    /// `[B, text_tokens, dim]` for sentence embeddings `[B, text_dim]` or token states
    /// `[B, L, text_dim]`, row `i` dropped where `!keep[i]`.
    fn forward(&self, text: &Tensor, keep: &[bool]) -> Result<Tensor> {
        let t = match &self.read {
            TextReader::Sentence { proj, tokens, dim } => {
                proj.forward(text)?.reshape((keep.len(), *tokens, *dim))?
            }
            TextReader::GoalQueries(q) => q.forward(text)?,
        };
        let rows = keep
            .iter()
            .enumerate()
            .map(|(i, &k)| if k { t.i(i) } else { Ok(self.null.clone()) })
            .collect::<Result<Vec<_>>>()?;
        Tensor::stack(&rows, 0)
    }
}

/// Learned goal queries that read MiniLM's token states (PyTorch's `nn.MultiheadAttention`
/// with a pre-norm on both sides, then an MLP; the paper's [GOAL] tokens and Q-Former, scaled
/// down).
#[derive(Debug)]
struct GoalQueries {
    heads: usize,
    proj: Linear,
    queries: Tensor,
    norm_q: LayerNorm,
    norm_kv: LayerNorm,
    /// Query, key and value projections: the rows of `attn.in_proj_weight`, in thirds.
    q: Linear,
    k: Linear,
    v: Linear,
    out: Linear,
    norm_mlp: LayerNorm,
    fc1: Linear,
    fc2: Linear,
}

impl GoalQueries {
    fn load(vb: &VarBuilder, cfg: &ImaginatorConfig) -> Result<Self> {
        let d = cfg.dim;
        let attn = vb.pp("attn");
        let w = attn.get((3 * d, d), "in_proj_weight")?;
        let b = attn.get(3 * d, "in_proj_bias")?;
        let third = |i: usize| -> Result<Linear> {
            Ok(Linear::new(
                w.narrow(0, i * d, d)?,
                Some(b.narrow(0, i * d, d)?),
            ))
        };
        Ok(Self {
            heads: cfg.heads,
            proj: linear(cfg.text_dim, d, vb.pp("proj"))?,
            queries: vb.get((cfg.text_tokens, d), "queries")?,
            norm_q: layer_norm(d, 1e-5, vb.pp("norm_q"))?,
            norm_kv: layer_norm(d, 1e-5, vb.pp("norm_kv"))?,
            q: third(0)?,
            k: third(1)?,
            v: third(2)?,
            out: linear(d, d, attn.pp("out_proj"))?,
            norm_mlp: layer_norm(d, 1e-5, vb.pp("norm_mlp"))?,
            fc1: linear(d, cfg.mlp, vb.pp("mlp").pp("0"))?,
            fc2: linear(cfg.mlp, d, vb.pp("mlp").pp("2"))?,
        })
    }

    /// `[B, text_tokens, dim]` for token states `[B, L, text_dim]`; all-zero rows are padding.
    fn forward(&self, states: &Tensor) -> Result<Tensor> {
        let (b, l, _) = states.dims3()?;
        let (t, d) = self.queries.dims2()?;
        let dh = d / self.heads;
        // −∞ where a key is padding (PyTorch's key_padding_mask).
        let pad = states.abs()?.sum(2)?.eq(0f32)?;
        let bias = pad
            .where_cond(
                &Tensor::full(f32::NEG_INFINITY, (b, l), states.device())?,
                &Tensor::zeros((b, l), DType::F32, states.device())?,
            )?
            .reshape((b, 1, 1, l))?;
        let kv = self.norm_kv.forward(&self.proj.forward(states)?)?;
        let q = self.queries.unsqueeze(0)?.expand((b, t, d))?;
        let heads = |x: Tensor, n: usize| -> Result<Tensor> {
            x.reshape((b, n, self.heads, dh))?
                .transpose(1, 2)?
                .contiguous()
        };
        let qh = heads(self.q.forward(&self.norm_q.forward(&q)?)?, t)?;
        let kh = heads(self.k.forward(&kv)?, l)?;
        let vh = heads(self.v.forward(&kv)?, l)?;
        let att =
            (qh.matmul(&kh.t()?.contiguous()?)? / (dh as f64).sqrt())?.broadcast_add(&bias)?;
        let att = candle_nn::ops::softmax_last_dim(&att)?;
        let h = att.matmul(&vh)?.transpose(1, 2)?.reshape((b, t, d))?;
        let x = (q + self.out.forward(&h)?)?;
        let m = self
            .fc2
            .forward(&self.fc1.forward(&self.norm_mlp.forward(&x)?)?.gelu_erf()?)?;
        x + m
    }
}

/// The condition tokens each net reads first: the instruction's (`text`), the horizon's
/// (`horizon`) and whether the instruction is followed (`instructed`, row 0 or 1).
#[derive(Debug)]
struct Conditions {
    text: Text,
    horizon: Embedding,
    instructed: Embedding,
}

impl Conditions {
    fn load(vb: &VarBuilder, cfg: &ImaginatorConfig) -> Result<Self> {
        Ok(Self {
            text: Text::load(vb.pp("text"), cfg)?,
            horizon: embedding(cfg.max_horizon + 1, cfg.dim, vb.pp("horizon"))?,
            instructed: embedding(2, cfg.dim, vb.pp("instructed"))?,
        })
    }

    /// `[B, text_tokens + 2, dim]`; `instructed` is `[B]` u32 (0 or 1).
    fn forward(
        &self,
        t: &Tensor,
        keep: &[bool],
        k: &Tensor,
        instructed: &Tensor,
    ) -> Result<Tensor> {
        Tensor::cat(
            &[
                self.text.forward(t, keep)?,
                self.horizon.forward(k)?.unsqueeze(1)?,
                self.instructed.forward(instructed)?.unsqueeze(1)?,
            ],
            1,
        )
    }
}

#[derive(Debug)]
struct Motion {
    conditions: Conditions,
    tokens: Embedding,
    pos: Tensor,
    queries: Tensor,
    blocks: Vec<Block>,
    norm: LayerNorm,
    shift: Linear,
    inventory: Linear,
}

impl Motion {
    fn load(vb: VarBuilder, cfg: &ImaginatorConfig) -> Result<Self> {
        Ok(Self {
            conditions: Conditions::load(&vb, cfg)?,
            tokens: embedding(cfg.codes + 2, cfg.dim, vb.pp("tokens"))?,
            pos: vb.get((TILES, cfg.dim), "pos")?,
            queries: vb.get((QUERIES, cfg.dim), "queries")?,
            blocks: blocks(vb.clone(), cfg, cfg.motion_layers)?,
            norm: layer_norm(cfg.dim, 1e-5, vb.pp("norm"))?,
            shift: linear(cfg.dim, cfg.side() * cfg.side(), vb.pp("shift"))?,
            inventory: linear(cfg.dim, INVENTORY_ITEMS.len() * COUNTS, vb.pp("inventory"))?,
        })
    }

    /// (shift logits `[B, shifts]`, inventory logits `[B, 16, 10]`).
    fn forward(
        &self,
        cur: &Tensor,
        text: &Tensor,
        keep: &[bool],
        k: &Tensor,
        instructed: &Tensor,
    ) -> Result<(Tensor, Tensor)> {
        let b = keep.len();
        let t = self.conditions.forward(text, keep, k, instructed)?;
        let (_, dim) = self.queries.dims2()?;
        let q = self.queries.unsqueeze(0)?.expand((b, QUERIES, dim))?;
        let tok = self.tokens.forward(cur)?.broadcast_add(&self.pos)?;
        let mut x = Tensor::cat(&[&t, &q, &tok], 1)?;
        for blk in &self.blocks {
            x = blk.forward(&x)?;
        }
        let n = t.dim(1)?;
        let x = self.norm.forward(&x.narrow(1, n, QUERIES)?)?;
        let shift = self.shift.forward(&x.i((.., 0))?)?;
        let inv =
            self.inventory
                .forward(&x.i((.., 1))?)?
                .reshape((b, INVENTORY_ITEMS.len(), COUNTS))?;
        Ok((shift, inv))
    }
}

#[derive(Debug)]
struct Painter {
    conditions: Conditions,
    tokens: Embedding,
    canvas: Embedding,
    pos: Tensor,
    blocks: Vec<Block>,
    norm: LayerNorm,
    head: Linear,
}

impl Painter {
    fn load(vb: VarBuilder, cfg: &ImaginatorConfig) -> Result<Self> {
        Ok(Self {
            conditions: Conditions::load(&vb, cfg)?,
            tokens: embedding(cfg.codes + 1, cfg.dim, vb.pp("tokens"))?,
            canvas: embedding(cfg.codes + 2, cfg.dim, vb.pp("canvas"))?,
            pos: vb.get((WORLD_TILES, cfg.dim), "pos")?,
            blocks: blocks(vb.clone(), cfg, cfg.painter_layers)?,
            norm: layer_norm(cfg.dim, 1e-5, vb.pp("norm"))?,
            head: linear(cfg.dim, cfg.codes, vb.pp("head"))?,
        })
    }

    /// Logits `[B, 63, codes]` of the sub-goal's world tiles.
    fn forward(
        &self,
        x_t: &Tensor,
        canvas: &Tensor,
        text: &Tensor,
        keep: &[bool],
        k: &Tensor,
        instructed: &Tensor,
    ) -> Result<Tensor> {
        let t = self.conditions.forward(text, keep, k, instructed)?;
        let tok =
            (self.tokens.forward(x_t)? + self.canvas.forward(canvas)?)?.broadcast_add(&self.pos)?;
        let mut x = Tensor::cat(&[&t, &tok], 1)?;
        for blk in &self.blocks {
            x = blk.forward(&x)?;
        }
        let n = t.dim(1)?;
        self.head
            .forward(&self.norm.forward(&x.narrow(1, n, WORLD_TILES)?)?)
    }
}

/// An imagined sub-goal.
#[derive(Debug, Clone, PartialEq)]
pub struct Imagined {
    /// World-view tokens, row-major 9 × 7.
    pub world: [usize; WORLD_TILES],
    /// Displacement of the view (dx, dy) in tiles.
    pub shift: (i64, i64),
    /// Count per inventory item.
    pub inventory: [usize; INVENTORY_ITEMS.len()],
}

/// How to decode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decoding {
    /// Unmasking rounds.
    pub steps: usize,
    /// Classifier-free guidance on the instruction (1: none).
    pub text_scale: f32,
    /// Classifier-free guidance on the current frame (1: none).
    pub image_scale: f32,
    /// An item's count changes only where the predicted probability that it differs from the
    /// current count is at least this (then to the likeliest other count); `None`: argmax.
    /// Training weights changed counts up, so plain argmax over-predicts change.
    pub change_threshold: Option<f32>,
}

/// The Imaginator.
#[derive(Debug)]
pub struct Imaginator {
    cfg: ImaginatorConfig,
    motion: Motion,
    painter: Painter,
}

fn first_argmax(v: &[f32]) -> usize {
    let mut best = 0;
    for (i, &x) in v.iter().enumerate() {
        if x > v[best] {
            best = i;
        }
    }
    best
}

/// The current world view seen from a player moved by `(dx, dy)`; `unknown` where the current
/// frame does not show it.
pub fn shifted_canvas(
    cur: &[usize; TILES],
    (dx, dy): (i64, i64),
    unknown: usize,
) -> [usize; WORLD_TILES] {
    std::array::from_fn(|p| {
        let (r, c) = ((p / GRID) as i64 + dy, (p % GRID) as i64 + dx);
        if (0..WORLD_ROWS as i64).contains(&r) && (0..GRID as i64).contains(&c) {
            cur[r as usize * GRID + c as usize]
        } else {
            unknown
        }
    })
}

/// Tiles still masked after each round (cosine schedule, 0 after the last).
fn unmask_schedule(steps: usize) -> Vec<usize> {
    (0..steps)
        .map(|s| {
            let f = (std::f64::consts::FRAC_PI_2 * (s + 1) as f64 / steps as f64).cos();
            (WORLD_TILES as f64 * f).floor().max(0.0) as usize
        })
        .collect()
}

fn guided(u: &Tensor, c: &Tensor, scale: f32) -> Result<Tensor> {
    u + ((c - u)? * f64::from(scale))?
}

impl Imaginator {
    /// Builds the Imaginator from `vb` (`motion.*`, `painter.*`).
    pub fn load(vb: VarBuilder, cfg: &ImaginatorConfig) -> Result<Self> {
        Ok(Self {
            cfg: cfg.clone(),
            motion: Motion::load(vb.pp("motion"), cfg)?,
            painter: Painter::load(vb.pp("painter"), cfg)?,
        })
    }

    /// Opens `imaginator.safetensors` and its card, refusing a bad file.
    pub fn open(path: &std::path::Path) -> std::result::Result<Self, crate::WeightsError> {
        let ckpt = crate::Checkpoint::open(path)?;
        let cfg: ImaginatorConfig = ckpt.config()?;
        Self::load(ckpt.var_builder(), &cfg).map_err(|e| ckpt.model_error(e))
    }

    /// The config.
    pub fn config(&self) -> &ImaginatorConfig {
        &self.cfg
    }

    fn ids(v: &[u32], rows: usize) -> Result<Tensor> {
        Tensor::from_slice(v, (rows, v.len() / rows), &Device::Cpu)
    }

    /// Raw motion logits for a batch (`cur` `[B, 81]` u32, `text` `[B, 384]`, `instructed`
    /// `[B]` u32).
    pub fn motion_logits(
        &self,
        cur: &Tensor,
        text: &Tensor,
        keep: &[bool],
        k: &Tensor,
        instructed: &Tensor,
    ) -> Result<(Tensor, Tensor)> {
        self.motion.forward(cur, text, keep, k, instructed)
    }

    /// Raw painter logits for a batch (`x_t`, `canvas` `[B, 63]` u32).
    pub fn painter_logits(
        &self,
        x_t: &Tensor,
        canvas: &Tensor,
        text: &Tensor,
        keep: &[bool],
        k: &Tensor,
        instructed: &Tensor,
    ) -> Result<Tensor> {
        self.painter.forward(x_t, canvas, text, keep, k, instructed)
    }

    /// Imagines the sub-goal `k` steps ahead of `cur` (81 tokens) for the instruction `text`
    /// (its sentence embedding, or its token states row after row for
    /// [`TextConditioning::GoalQueries`]), as the instruction being followed (`instructed` = 1: the runtime's
    /// instruction is the one in force); `cur_counts` are the current frame's inventory counts
    /// (−1: unknown).
    pub fn imagine(
        &self,
        cur: &[usize; TILES],
        text: &[f32],
        k: usize,
        how: Decoding,
        cur_counts: &[i64; INVENTORY_ITEMS.len()],
    ) -> Result<Imagined> {
        let cfg = &self.cfg;
        let k = k.min(cfg.max_horizon) as u32;
        let cur_ids: Vec<u32> = cur.iter().map(|&t| t as u32).collect();
        let guide_text = how.text_scale != 1.0;
        let rows = if guide_text { 2 } else { 1 };
        let text_t = match cfg.text_conditioning {
            TextConditioning::Sentence => Tensor::from_slice(text, (1, text.len()), &Device::Cpu)?,
            TextConditioning::GoalQueries => Tensor::from_slice(
                text,
                (1, text.len() / cfg.text_dim, cfg.text_dim),
                &Device::Cpu,
            )?,
        };
        let texts = Tensor::cat(&vec![&text_t; rows], 0)?;
        let keep = [true, false];
        let cur_t = Self::ids(&cur_ids.repeat(rows), rows)?;
        let ks = Tensor::from_slice(&vec![k; rows], rows, &Device::Cpu)?;
        let instructed = |n: usize| Tensor::from_slice(&vec![1u32; n], n, &Device::Cpu);
        let (shift, inv) =
            self.motion
                .forward(&cur_t, &texts, &keep[..rows], &ks, &instructed(rows)?)?;
        let (shift, inv) = if guide_text {
            (
                guided(&shift.i(1)?, &shift.i(0)?, how.text_scale)?,
                guided(&inv.i(1)?, &inv.i(0)?, how.text_scale)?,
            )
        } else {
            (shift.i(0)?, inv.i(0)?)
        };
        let c = first_argmax(&shift.to_vec1::<f32>()?);
        let side = cfg.side();
        let max_shift = cfg.max_shift as i64;
        let shift = ((c % side) as i64 - max_shift, (c / side) as i64 - max_shift);
        let inv = inv.to_vec2::<f32>()?;
        let inventory: [usize; INVENTORY_ITEMS.len()] = std::array::from_fn(|i| {
            let row = &inv[i];
            let best = first_argmax(row);
            let (Some(tau), Ok(cur)) = (how.change_threshold, usize::try_from(cur_counts[i]))
            else {
                return best;
            };
            let cur = cur.min(COUNTS - 1);
            let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            let z: f32 = row.iter().map(|&l| (l - max).exp()).sum();
            let stay = (row[cur] - max).exp() / z;
            if 1.0 - stay >= tau {
                let mut other = row.clone();
                other[cur] = f32::NEG_INFINITY;
                first_argmax(&other)
            } else {
                cur
            }
        });

        let canvas = shifted_canvas(cur, shift, cfg.unknown_id() as usize);
        let canvas: Vec<u32> = canvas.iter().map(|&t| t as u32).collect();
        let null = vec![cfg.null_id(); WORLD_TILES];
        let guide_image = how.image_scale != 1.0;
        // Passes: (canvas, text), (canvas, ∅) when guided, (∅, ∅) when guided on the image.
        let mut canvases = canvas.clone();
        let mut keeps = vec![true];
        if guide_text || guide_image {
            canvases.extend_from_slice(&canvas);
            keeps.push(false);
        }
        if guide_image {
            canvases.extend_from_slice(&null);
            keeps.push(false);
        }
        let passes = keeps.len();
        let canvas_t = Self::ids(&canvases, passes)?;
        let texts = Tensor::cat(&vec![&text_t; passes], 0)?;
        let ks_p = Tensor::from_slice(&vec![k; passes], passes, &Device::Cpu)?;
        let instructed_p = instructed(passes)?;
        let mut x = vec![cfg.mask_id(); WORLD_TILES];
        for left in unmask_schedule(how.steps) {
            let x_t = Self::ids(&x.repeat(passes), passes)?;
            let l = self
                .painter
                .forward(&x_t, &canvas_t, &texts, &keeps, &ks_p, &instructed_p)?;
            let logits = if passes == 1 {
                l.i(0)?
            } else {
                let (full, no_text) = (l.i(0)?, l.i(1)?);
                let out = guided(&no_text, &full, how.text_scale)?;
                if guide_image {
                    (out + ((no_text - l.i(2)?)? * f64::from(how.image_scale - 1.0))?)?
                } else {
                    out
                }
            };
            let prob = candle_nn::ops::softmax_last_dim(&logits.to_dtype(DType::F32)?)?;
            let prob = prob.to_vec2::<f32>()?;
            // Confidence in steps of 1e-4, ties to the lower position: equal contexts give
            // confidences equal up to float noise, which must not decide the order.
            let mut masked: Vec<(usize, i64, u32)> = (0..WORLD_TILES)
                .filter(|&p| x[p] == cfg.mask_id())
                .map(|p| {
                    let best = first_argmax(&prob[p]);
                    (p, (prob[p][best] * 1e4).floor() as i64, best as u32)
                })
                .collect();
            let reveal = masked.len().saturating_sub(left);
            masked.sort_by_key(|m| std::cmp::Reverse(m.1)); // stable: ties keep the lower position first
            for &(p, _, token) in &masked[..reveal] {
                x[p] = token;
            }
        }
        Ok(Imagined {
            world: std::array::from_fn(|p| x[p] as usize),
            shift,
            inventory,
        })
    }
}
