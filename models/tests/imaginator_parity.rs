//! The tile tokenizer and the `coi` Imaginator give Python's results on their golden vectors
//! (`weights/tiles.golden.safetensors`, `weights/imaginator.golden.safetensors`; no torch).
//! `COI_IMAGINATOR_WEIGHTS` points the Imaginator checks at another folder (a fresh export).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use coi_models::tiles::{TILES, WORLD_TILES};
use coi_models::{Decoding, Imaginator, Lighting, Tokenizer};

fn weights() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("weights")
}

fn imaginator_dir() -> PathBuf {
    std::env::var_os("COI_IMAGINATOR_WEIGHTS").map_or_else(weights, PathBuf::from)
}

fn golden(path: &Path) -> HashMap<String, Tensor> {
    candle_core::safetensors::load(path, &Device::Cpu).expect("golden vectors")
}

fn rows_i64(t: &Tensor) -> Vec<Vec<i64>> {
    t.to_dtype(DType::I64)
        .and_then(|t| t.to_vec2::<i64>())
        .expect("int rows")
}

fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
    (a - b)
        .and_then(|d| d.abs())
        .and_then(|d| d.flatten_all())
        .and_then(|d| d.max(0))
        .and_then(|d| d.to_scalar::<f32>())
        .expect("comparing tensors")
}

#[test]
fn the_tokenizer_encodes_and_decodes_as_python_does() {
    let tok = Tokenizer::open(&weights().join("tiles.safetensors")).expect("tokenizer");
    let g = golden(&weights().join("tiles.golden.safetensors"));
    let n = g["frame"].dim(0).expect("frames");
    let levels: Vec<i64> = g["level"].to_vec1::<i64>().expect("levels");
    let sleeping: Vec<i64> = g["sleeping"].to_vec1::<i64>().expect("sleeping");
    let tokens = rows_i64(&g["tokens"]);
    let inventory = rows_i64(&g["inventory"]);
    let mut lit_frames = 0;
    for i in 0..n {
        let frame: Vec<u8> = g["frame"]
            .get(i)
            .and_then(|f| f.flatten_all())
            .and_then(|f| f.to_vec1::<u8>())
            .expect("frame");
        let (mode, lighting) = tok.estimate_lighting(&frame);
        // Modes list every daylight level awake, then every level asleep.
        let per_state = (tok.modes().len() / 2) as i64;
        assert_eq!(
            mode as i64,
            levels[i] + sleeping[i] * per_state,
            "frame {i}: lighting mode"
        );
        assert_eq!(lighting, tok.modes()[mode], "frame {i}");
        lit_frames += usize::from(lighting != Lighting::UNLIT);
        let (got, _) = tok.encode(&frame);
        let want: Vec<usize> = tokens[i].iter().map(|&t| t as usize).collect();
        assert_eq!(got.to_vec(), want, "frame {i}: tokens");
        let mut decoded = vec![0u8; 64 * 64 * 3];
        tok.decode(&got, lighting, &mut decoded);
        let want: Vec<u8> = g["decoded"]
            .get(i)
            .and_then(|f| f.flatten_all())
            .and_then(|f| f.to_vec1::<u8>())
            .expect("decoded");
        assert!(decoded == want, "frame {i}: decoded pixels differ");
        assert_eq!(tok.read_inventory(&got).to_vec(), inventory[i], "frame {i}");
    }
    assert!(lit_frames >= 4, "the golden frames must include lit ones");
}

#[test]
fn the_imaginator_matches_pytorch_golden_vectors() {
    let dir = imaginator_dir();
    let net = Imaginator::open(&dir.join("imaginator.safetensors")).expect("imaginator");
    let g = golden(&dir.join("imaginator.golden.safetensors"));
    let cur = g["cur"].to_dtype(DType::U32).expect("cur");
    let n = cur.dim(0).expect("rows");
    let keep = vec![true; n];
    let k = g["k"].to_dtype(DType::U32).expect("k");
    let (shift, inv) = net
        .motion_logits(&cur, &g["text"], &keep, &k)
        .expect("motion");
    let canvas = g["canvas"].to_dtype(DType::U32).expect("canvas");
    let x_t = g["x_t"].to_dtype(DType::U32).expect("x_t");
    let paint = net
        .painter_logits(&x_t, &canvas, &g["text"], &keep, &k)
        .expect("painter");
    let null =
        Tensor::full(net.config().codes as u32 + 1, canvas.dims(), &Device::Cpu).expect("null");
    let paint_null = net
        .painter_logits(&x_t, &null, &g["text"], &vec![false; n], &k)
        .expect("painter");
    for (name, got) in [
        ("shift_logits", &shift),
        ("inventory_logits", &inv),
        ("paint_logits", &paint),
        ("paint_null_logits", &paint_null),
    ] {
        let err = max_abs_diff(got, &g[name]);
        assert!(err <= 1e-3, "{name}: max abs error {err}");
    }
    let cur_rows = rows_i64(&g["cur"]);
    let text = g["text"].to_vec2::<f32>().expect("text");
    let ks = g["k"].to_vec1::<i64>().expect("k");
    let counts = rows_i64(&g["cur_counts"]);
    for (prefix, how) in [
        (
            "",
            Decoding {
                steps: 4,
                text_scale: 1.0,
                image_scale: 1.0,
                change_threshold: None,
            },
        ),
        (
            "guided_",
            Decoding {
                steps: 4,
                text_scale: 2.0,
                image_scale: 1.5,
                change_threshold: Some(0.7),
            },
        ),
    ] {
        let world = rows_i64(&g[&format!("{prefix}world")]);
        let shift = rows_i64(&g[&format!("{prefix}shift")]);
        let inventory = rows_i64(&g[&format!("{prefix}inventory")]);
        // A tile whose two likeliest codes are within float noise may decode either way in
        // candle and PyTorch (and move the later rounds' order); anything more is a bug.
        let (mut tiles, mut differ) = (0, 0);
        for i in 0..n {
            let cur: [usize; TILES] = std::array::from_fn(|t| cur_rows[i][t] as usize);
            let cur_counts: [i64; 16] = std::array::from_fn(|j| counts[i][j]);
            let im = net
                .imagine(&cur, &text[i], ks[i] as usize, how, &cur_counts)
                .expect("imagine");
            assert_eq!(
                (im.shift.0, im.shift.1),
                (shift[i][0], shift[i][1]),
                "{prefix}row {i}: shift"
            );
            let inv: Vec<i64> = im.inventory.iter().map(|&c| c as i64).collect();
            assert_eq!(inv, inventory[i], "{prefix}row {i}: inventory");
            let w: Vec<i64> = im.world.iter().map(|&c| c as i64).collect();
            assert_eq!(w.len(), WORLD_TILES);
            tiles += w.len();
            differ += w.iter().zip(&world[i]).filter(|(a, b)| a != b).count();
        }
        assert!(
            differ * 100 <= 3 * tiles,
            "{prefix}decoding: {differ} of {tiles} world tiles differ from PyTorch's"
        );
    }
}
