//! A bad weights file is refused with an error that names the file and the tensor.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use coi_models::{PolicyNet, WeightsError};

fn committed() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/policy_net.safetensors")
}

/// Writes `tensors` as `<dir>/policy_net.safetensors` with the committed config beside it.
fn write(dir: &Path, tensors: &HashMap<String, Tensor>) -> PathBuf {
    let path = dir.join("policy_net.safetensors");
    candle_core::safetensors::save(tensors, &path).expect("saving");
    std::fs::copy(
        committed().with_extension("json"),
        path.with_extension("json"),
    )
    .expect("config");
    path
}

fn tensors() -> HashMap<String, Tensor> {
    candle_core::safetensors::load(committed(), &Device::Cpu).expect("committed weights")
}

fn refused(path: &Path) -> String {
    let err = PolicyNet::open(path).expect_err("a bad file must be refused");
    let text = err.to_string();
    assert!(text.contains(&path.display().to_string()), "{text}");
    text
}

#[test]
fn missing_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("policy_net.safetensors");
    assert!(matches!(
        PolicyNet::open(&path),
        Err(WeightsError::Io { .. })
    ));
    refused(&path);
}

#[test]
fn truncated_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = write(dir.path(), &tensors());
    let bytes = std::fs::read(&path).expect("read");
    std::fs::write(&path, &bytes[..bytes.len() * 2 / 3]).expect("truncate");
    let text = refused(&path);
    assert!(text.contains("not a valid safetensors file"), "{text}");
}

#[test]
fn missing_tensor() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut t = tensors();
    t.remove("head.fc2.weight");
    let text = refused(&write(dir.path(), &t));
    assert!(text.contains("head.fc2.weight"), "{text}");
}

#[test]
fn wrong_shape() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut t = tensors();
    t.insert(
        "head.fc1.bias".into(),
        Tensor::zeros(7, candle_core::DType::F32, &Device::Cpu).expect("zeros"),
    );
    let text = refused(&write(dir.path(), &t));
    assert!(
        text.contains("head.fc1.bias") || text.contains("shape"),
        "{text}"
    );
}

#[test]
fn a_network_that_also_sees_earlier_frames_is_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut t = tensors();
    let patch = t["frame_encoder.patch.weight"].clone();
    let grown = Tensor::cat(&[&patch, &patch.zeros_like().expect("zeros")], 1).expect("cat");
    t.insert("frame_encoder.patch.weight".into(), grown);
    let path = write(dir.path(), &t);
    let card = std::fs::read_to_string(path.with_extension("json")).expect("card");
    let mut card: serde_json::Value = serde_json::from_str(&card).expect("json");
    card["config"]["history"] = 1.into();
    std::fs::write(path.with_extension("json"), card.to_string()).expect("card");
    let text = refused(&path);
    assert!(text.contains("history 1"), "{text}");
}

#[test]
fn not_finite() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut t = tensors();
    let bias = &t["goal_encoder.mix.bias"];
    let mut values = bias
        .to_dtype(candle_core::DType::F32)
        .and_then(|b| b.to_vec1::<f32>())
        .expect("bias");
    values[3] = f32::NAN;
    t.insert(
        "goal_encoder.mix.bias".into(),
        Tensor::new(values, &Device::Cpu).expect("tensor"),
    );
    let path = write(dir.path(), &t);
    let err = PolicyNet::open(&path).expect_err("NaN refused");
    assert!(
        matches!(&err, WeightsError::NotFinite { tensor, .. } if tensor == "goal_encoder.mix.bias")
    );
    refused(&path);
}

fn weights_file(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("weights")
        .join(name)
}

/// A copy of the committed `file` (and its card) without `tensor` is refused by `open`, with
/// an error naming the tensor and the copy.
fn refused_without_tensor<M: std::fmt::Debug>(
    file: &str,
    tensor: &str,
    open: impl Fn(&Path) -> Result<M, WeightsError>,
) {
    let dir = tempfile::tempdir().expect("tempdir");
    let src = weights_file(file);
    let mut t = candle_core::safetensors::load(&src, &Device::Cpu).expect("committed model");
    assert!(t.remove(tensor).is_some(), "{file} has no {tensor}");
    let path = dir.path().join(file);
    candle_core::safetensors::save(&t, &path).expect("saving");
    std::fs::copy(src.with_extension("json"), path.with_extension("json")).expect("card");
    let text = open(&path).expect_err("refused").to_string();
    assert!(
        text.contains(tensor) && text.contains(&path.display().to_string()),
        "{text}"
    );
}

#[test]
fn an_imaginator_missing_a_tensor_is_refused_naming_it() {
    refused_without_tensor(
        "imaginator.safetensors",
        "painter.blocks.1.attn.qkv.weight",
        coi_models::Imaginator::open,
    );
}

#[test]
fn a_tokenizer_whose_tables_do_not_fit_its_codebook_is_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let src = weights_file("tiles.safetensors");
    let mut t = candle_core::safetensors::load(&src, &Device::Cpu).expect("committed tokenizer");
    let codes = t["codes"].narrow(0, 0, 10).expect("fewer codes");
    t.insert("codes".into(), codes);
    let path = dir.path().join("tiles.safetensors");
    candle_core::safetensors::save(&t, &path).expect("saving");
    let err = coi_models::Tokenizer::open(&path).expect_err("refused");
    let text = err.to_string();
    assert!(text.contains("do not fit 10 codes"), "{text}");
}

#[test]
fn a_latent_diffusion_missing_a_tensor_is_refused_naming_it() {
    refused_without_tensor(
        "latent_diffusion.safetensors",
        "unet.attn_up.attn2.k.weight",
        coi_models::LatentDiffusion::open,
    );
}

#[test]
fn a_goal_generator_missing_a_tensor_is_refused_naming_it() {
    refused_without_tensor(
        "goal_generator.safetensors",
        "decoder.conv.1.weight",
        coi_models::GoalGenerator::open,
    );
}
