//! Path-finding on the semantic window around the player.
//!
//! States are (tile, facing). A move action always turns the player; it also steps when the
//! tile ahead is walkable. So "face a tree" and "stand on grass facing grass" are both just
//! states to search for. Lava and creatures are never entered.

use std::collections::VecDeque;

use coi_protocol::payload::actions::MOVES;
use coi_protocol::payload::{SEMANTIC_SIZE, WorldState, semantic};

const N: i32 = SEMANTIC_SIZE as i32;
/// The player's tile in window coordinates.
pub const CENTER: (i32, i32) = (N / 2, N / 2);

/// A tile in window coordinates.
pub type Tile = (i32, i32);

/// The semantic window as a grid.
#[derive(Debug)]
pub struct Grid<'a> {
    world: &'a WorldState,
}

impl<'a> Grid<'a> {
    /// Wraps a world state.
    pub fn new(world: &'a WorldState) -> Self {
        Self { world }
    }

    /// Semantic id at a window tile ([`semantic::NONE`] outside).
    pub fn at(&self, (x, y): Tile) -> u8 {
        self.world.around(x - CENTER.0, y - CENTER.1)
    }

    /// Whether the player can step onto the tile (grass, sand, path; no creature).
    pub fn walkable(&self, tile: Tile) -> bool {
        matches!(
            self.at(tile),
            semantic::GRASS | semantic::SAND | semantic::PATH
        )
    }

    /// The index of the player's facing direction in [`MOVES`].
    pub fn facing(&self) -> usize {
        let f = (
            i32::from(self.world.facing_x),
            i32::from(self.world.facing_y),
        );
        MOVES
            .iter()
            .position(|&(_, dx, dy)| (dx, dy) == f)
            .unwrap_or(3)
    }

    /// Breadth-first search from the player's state to the nearest state (tile, facing) for
    /// which `goal(tile, facing_tile)` holds. Returns the first move action and the path
    /// length, or `None` if no such state is reachable. A goal that already holds returns
    /// `Some((None, 0))`.
    pub fn search(&self, goal: impl Fn(Tile, Tile) -> bool) -> Option<(Option<u8>, usize)> {
        let start = (CENTER, self.facing());
        let ahead = |(x, y): Tile, d: usize| (x + MOVES[d].1, y + MOVES[d].2);
        if goal(start.0, ahead(start.0, start.1)) {
            return Some((None, 0));
        }
        let index = |(x, y): Tile, d: usize| ((x * N + y) as usize) * 4 + d;
        let mut first: Vec<Option<(u8, usize)>> = vec![None; (N * N * 4) as usize];
        let mut queue = VecDeque::new();
        first[index(start.0, start.1)] = Some((0, 0));
        queue.push_back(start);
        while let Some((tile, facing)) = queue.pop_front() {
            let (first_action, depth) = first[index(tile, facing)].unwrap_or((0, 0));
            for (d, &(action, dx, dy)) in MOVES.iter().enumerate() {
                let target = (tile.0 + dx, tile.1 + dy);
                let next = if self.walkable(target) { target } else { tile };
                if !(0..N).contains(&next.0) || !(0..N).contains(&next.1) {
                    continue;
                }
                let slot = index(next, d);
                if first[slot].is_some() {
                    continue;
                }
                let action = if depth == 0 { action } else { first_action };
                first[slot] = Some((action, depth + 1));
                if goal(next, ahead(next, d)) {
                    return Some((Some(action), depth + 1));
                }
                queue.push_back((next, d));
            }
        }
        None
    }

    /// Breadth-first distances (in steps) from the player to every walkable tile.
    pub fn distances(&self) -> Vec<Option<u32>> {
        let mut dist = vec![None; (N * N) as usize];
        let idx = |(x, y): Tile| (x * N + y) as usize;
        dist[idx(CENTER)] = Some(0);
        let mut queue = VecDeque::from([CENTER]);
        while let Some(tile) = queue.pop_front() {
            let d = dist[idx(tile)].unwrap_or(0);
            for &(_, dx, dy) in &MOVES {
                let next = (tile.0 + dx, tile.1 + dy);
                if self.walkable(next) && dist[idx(next)].is_none() {
                    dist[idx(next)] = Some(d + 1);
                    queue.push_back(next);
                }
            }
        }
        dist
    }

    /// Whether any tile within Chebyshev distance `r` of the player has id `id`.
    pub fn near(&self, id: u8, r: i32) -> bool {
        (-r..=r).any(|dx| (-r..=r).any(|dy| self.at((CENTER.0 + dx, CENTER.1 + dy)) == id))
    }
}
