//! The arrays of one chunk file (`n` = steps in the chunk, `m` = events in it).
//!
//! | name            | dtype | shape        | meaning                                           |
//! |-----------------|-------|--------------|---------------------------------------------------|
//! | `step`          | u64   | [n]          | step index within the episode                     |
//! | `frame`         | u8    | [n,64,64,3]  | RGB observation, `[y][x][c]`                      |
//! | `action`        | i16   | [n]          | action applied to this frame (-1: none, last)     |
//! | `action_missed` | u8    | [n]          | 1 if no action came before the deadline (noop)    |
//! | `perturbed`     | u8    | [n]          | 1 if the action was a deliberate perturbation     |
//! | `instruction_id`| u32   | [n]          | instruction in force (0: none); texts in meta     |
//! | `expert_action` | i16   | [n]          | expert's action here (DAgger label; -1: none)     |
//! | `goal_step`     | i64   | [n]          | step the acting goal was made from (-1: no goal)  |
//! | `player_pos`    | i32   | [n,2]        | world tile (x, y)                                 |
//! | `facing`        | i8    | [n,2]        | (x, y) facing direction                           |
//! | `sleeping`      | u8    | [n]          | 1 while asleep                                    |
//! | `daylight`      | f32   | [n]          | 0..1                                              |
//! | `inventory`     | u8    | [n,16]       | `coi_protocol::payload::INVENTORY_ITEMS` order    |
//! | `achievements`  | u32   | [n,22]       | `coi_protocol::payload::ACHIEVEMENTS` order       |
//! | `semantic`      | u8    | [n,64,64]    | window around the player, `[x][y]`                |
//! | `event_step`    | u64   | [m]          | step of each event                                |
//! | `event_kind`    | u8    | [m]          | index into meta `event_names`                     |
//! | `event_amount`  | u32   | [m]          | increase                                          |
//! | `oracle_step`   | u64   | [o]          | source step of each oracle look-ahead frame       |
//! | `oracle_frame`  | u8    | [o,64,64,3]  | the oracle's look-ahead frames (o: made in chunk) |
//!
//! `expert_action`, `goal_step`, `oracle_step` and `oracle_frame` came with DAgger; readers
//! treat a chunk without them as "no label, no goal, no oracle frame".

/// File name of chunk `index`.
pub fn file_name(index: usize) -> String {
    format!("chunk-{index:06}.npz")
}
