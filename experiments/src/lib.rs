//! coi's experiments, each a set of `coi_runtime::run` sessions: the programmatic evaluation
//! and the DAgger rollouts (`eval`), play collection (`collect`) and Goal Drift over it
//! (`data`), the bench (`bench`) and the expert's success table (`expert_table`). `workers`
//! runs one session per core with a progress bar.

pub mod bench;
pub mod collect;
pub mod data;
pub mod eval;
pub mod expert_table;
pub mod report;
pub mod workers;
