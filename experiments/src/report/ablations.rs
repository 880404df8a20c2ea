//! The ablations that retrain models (the paper's Table 3 and Fig. 7): `training/ablations.sh`
//! trains one `coi` imaginator per row (the Goal Drift variants, learned goal queries, a family
//! of instructions held out) into `<out>/ablations`, resumably, evaluates them through the
//! runtime and writes their tables, which the report takes in.

use std::path::Path;
use std::process::Command;

use anyhow::Context;

use super::ReportOptions;

/// The script, from the repository root (where the report runs).
const SCRIPT: &str = "training/ablations.sh";

/// Runs (or resumes) the ablations and returns their tables, headings one level down.
pub fn ablations(opts: &ReportOptions, _figures: &Path) -> anyhow::Result<(String, f64)> {
    let dir = std::path::absolute(opts.out.join("ablations"))
        .context("resolving the ablations' folder")?;
    anyhow::ensure!(
        Path::new(SCRIPT).is_file(),
        "the ablations part runs {SCRIPT} from the repository root"
    );
    let p = opts.profile;
    let status = Command::new("bash")
        .arg(SCRIPT)
        .arg(p.ablation_steps.to_string())
        .arg(p.ablation_seeds.to_string())
        .arg(&dir)
        .arg(&dir)
        .env("COI_BIN_DIR", &opts.bin_dir)
        .env("COI_WEIGHTS_DIR", &opts.weights_dir)
        .status()
        .with_context(|| format!("starting {SCRIPT}"))?;
    anyhow::ensure!(status.success(), "{SCRIPT} failed ({status})");
    let path = dir.join("ablations.md");
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    Ok((format!("\n{}", demote(&text)), 0.0))
}

/// Every Markdown heading one level down (the ablations' title becomes a section).
fn demote(md: &str) -> String {
    md.lines()
        .map(|l| {
            if l.starts_with('#') {
                format!("#{l}\n")
            } else {
                format!("{l}\n")
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn headings_go_one_level_down_and_the_rest_stays() {
        assert_eq!(demote("# A\n\ntext #1\n## B\n"), "## A\n\ntext #1\n### B\n");
    }
}
