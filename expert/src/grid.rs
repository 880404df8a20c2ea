//! Path-finding on the semantic window around the player.
//!
//! States are (tile, facing). A move action always turns the player; it also steps when the
//! tile ahead is walkable. So "face a tree" and "stand on grass facing grass" are both just
//! states to search for. Creatures are never entered, and lava is never moved toward: a move
//! toward lava does not turn the player, it walks in (Crafter's `Player._move`), so the
//! player faces lava only by walking up to it.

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
                if self.at(target) == semantic::LAVA {
                    continue;
                }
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

#[cfg(test)]
mod tests {
    use coi_protocol::payload::actions::{MOVE_LEFT, MOVE_RIGHT};

    use super::*;

    /// A world of grass with `tiles` placed at offsets from the player, who faces up.
    fn world(tiles: &[((i32, i32), u8)]) -> Box<WorldState> {
        // SAFETY: WorldState is plain old data: all-zero bytes are valid.
        let mut w: Box<WorldState> = unsafe { Box::new(std::mem::zeroed()) };
        w.semantic.fill(semantic::GRASS);
        for &((dx, dy), id) in tiles {
            w.semantic[((CENTER.0 + dx) * N + CENTER.1 + dy) as usize] = id;
        }
        (w.facing_x, w.facing_y) = (0, -1);
        w
    }

    #[test]
    fn the_search_walks_up_to_a_target_and_faces_it() {
        let w = world(&[((2, 0), semantic::TREE)]);
        let grid = Grid::new(&w);
        let tree = |_, ahead| grid.at(ahead) == semantic::TREE;
        assert_eq!(grid.search(tree), Some((Some(MOVE_RIGHT), 1)));
        // Beside it already, facing away: one move turns toward it without stepping.
        let w = world(&[((1, 0), semantic::TREE)]);
        let grid = Grid::new(&w);
        let tree = |_, ahead| grid.at(ahead) == semantic::TREE;
        assert_eq!(grid.search(tree), Some((Some(MOVE_RIGHT), 1)));
    }

    #[test]
    fn the_search_never_moves_toward_lava() {
        // Facing lava one tile to the right: turning right would walk in. The way to face it
        // is to step left and walk back.
        let w = world(&[((1, 0), semantic::LAVA)]);
        let grid = Grid::new(&w);
        let lava = |_, ahead| grid.at(ahead) == semantic::LAVA;
        assert_eq!(grid.search(lava), Some((Some(MOVE_LEFT), 2)));
        // A tree behind lava is reached around it, never through it.
        let w = world(&[((1, 0), semantic::LAVA), ((2, 0), semantic::TREE)]);
        let grid = Grid::new(&w);
        let tree = |_, ahead| grid.at(ahead) == semantic::TREE;
        let (first, depth) = grid.search(tree).expect("a path around");
        assert_ne!(first, Some(MOVE_RIGHT));
        assert!(depth > 1, "{depth}");
    }

    #[test]
    fn distances_cover_walkable_tiles_only() {
        let w = world(&[((1, 0), semantic::LAVA), ((0, 1), semantic::WATER)]);
        let dist = Grid::new(&w).distances();
        let at = |dx: i32, dy: i32| dist[((CENTER.0 + dx) * N + CENTER.1 + dy) as usize];
        assert_eq!(at(0, 0), Some(0));
        assert_eq!(at(1, 0), None);
        assert_eq!(at(0, 1), None);
        assert_eq!(at(-1, 0), Some(1));
        assert_eq!(at(2, 0), Some(4), "around the lava");
    }
}
