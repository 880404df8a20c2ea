//! The folders of a dataset.
//!
//! ```text
//! <root>/collection.json           the resolved collection plan (written first; resume checks it)
//! <root>/splits.json               world seeds per split, and the evaluation range
//! <root>/blocks/block-NNNNN/       one `coi run` session: episodes/, results/, logs/
//! <root>/blocks/block-NNNNN/done.json   written last: the block is complete
//! <root>/index/episodes.json       every readable episode: path, seed, split, steps, rules
//! <root>/index/events.npz          episode, step, kind, amount (counters + explore)
//! <root>/index/triplets.npz        Goal Drift triplets, all variants (see `drift`)
//! <root>/index/drift.json          the drift config, counts, dropped and skipped
//! ```

use std::path::{Path, PathBuf};

/// Where datasets and training checkpoints live between sessions, outside the work tree:
/// `$COI_CACHE`, else `$XDG_CACHE_HOME/coi`, else `$HOME/.cache/coi` (else `.cache/coi`).
/// The Python side (`coi_training.data.cache_root`) resolves the same folder.
pub fn cache_root() -> PathBuf {
    let var = |name: &str| {
        std::env::var_os(name)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    };
    var("COI_CACHE")
        .or_else(|| var("XDG_CACHE_HOME").map(|p| p.join("coi")))
        .or_else(|| var("HOME").map(|p| p.join(".cache").join("coi")))
        .unwrap_or_else(|| PathBuf::from(".cache/coi"))
}

/// The default play dataset: `<cache_root>/play`.
pub fn default_play_root() -> PathBuf {
    cache_root().join("play")
}

/// A dataset root.
#[derive(Debug, Clone)]
pub struct DataDir {
    /// The root folder.
    pub root: PathBuf,
}

impl DataDir {
    /// The dataset under `root`.
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }

    /// The collection plan.
    pub fn collection(&self) -> PathBuf {
        self.root.join("collection.json")
    }

    /// Seeds per split.
    pub fn splits(&self) -> PathBuf {
        self.root.join("splits.json")
    }

    /// Folder of all blocks.
    pub fn blocks(&self) -> PathBuf {
        self.root.join("blocks")
    }

    /// Folder of block `index`.
    pub fn block(&self, index: usize) -> PathBuf {
        self.blocks().join(format!("block-{index:05}"))
    }

    /// Marker of a complete block.
    pub fn block_done(&self, index: usize) -> PathBuf {
        self.block(index).join("done.json")
    }

    /// Folder of the index `coi drift` writes.
    pub fn index(&self) -> PathBuf {
        self.root.join("index")
    }

    /// Episode list.
    pub fn episodes(&self) -> PathBuf {
        self.index().join("episodes.json")
    }

    /// Events.
    pub fn events(&self) -> PathBuf {
        self.index().join("events.npz")
    }

    /// Triplets.
    pub fn triplets(&self) -> PathBuf {
        self.index().join("triplets.npz")
    }

    /// Drift report.
    pub fn drift(&self) -> PathBuf {
        self.index().join("drift.json")
    }

    /// `path` relative to the root (as stored in the index), or as is.
    pub fn relative(&self, path: &Path) -> PathBuf {
        path.strip_prefix(&self.root)
            .map_or_else(|_| path.to_path_buf(), Path::to_path_buf)
    }
}
