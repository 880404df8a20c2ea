//! A watch on the machine itself during real-time runs: one thread per CPU this process may
//! run on, pinned there, sleeping [`TICK`] at a time. A wake-up at least [`THRESHOLD`] late is
//! a stall: that CPU (or the whole virtual machine) ran nothing of ours for that long, so a
//! process on it could not keep a frame's deadline whatever it did. The threads wake 200
//! times a second each and do nothing else, a few microseconds of CPU per wake-up.
//!
//! With it, a missed action can be told from one the deployment caused: env-bridge reports
//! its misses in its status, the session notes the window in which each arrived, and a miss
//! whose window held a stall is the machine's.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use parking_lot::Mutex;

/// How long each watch thread sleeps between two looks at the clock.
pub const TICK: Duration = Duration::from_millis(5);

/// A wake-up this much later than asked is a stall: below the 30 ms of slack a frame has at
/// 30 frames/s, above what the scheduler makes a freshly woken thread wait on a busy CPU.
pub const THRESHOLD: Duration = Duration::from_millis(20);

/// A time the machine ran nothing of a watch thread's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stall {
    /// When the thread should have woken.
    pub from: Instant,
    /// When it woke.
    pub to: Instant,
}

impl Stall {
    /// Whether it overlaps `[from, to]`.
    pub fn overlaps(&self, from: Instant, to: Instant) -> bool {
        self.from <= to && self.to >= from
    }
}

/// A status of env-bridge that reported new misses, and the window since its previous one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MissWindow {
    /// A little before the previous status arrived.
    pub from: Instant,
    /// When this status arrived.
    pub to: Instant,
    /// The misses it added.
    pub misses: u64,
}

/// Of the misses reported in `windows`, those whose window held one of `stalls`.
pub fn misses_in(windows: &[MissWindow], stalls: &[Stall]) -> u64 {
    windows
        .iter()
        .filter(|w| stalls.iter().any(|s| s.overlaps(w.from, w.to)))
        .map(|w| w.misses)
        .sum()
}

/// The running watch; dropping it stops its threads.
#[derive(Debug)]
pub struct StallWatch {
    stalls: Arc<Mutex<Vec<Stall>>>,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
}

impl StallWatch {
    /// Starts a thread on each CPU of `cpus` (one unpinned thread for an empty list).
    pub fn start(cpus: &[usize]) -> Self {
        let stalls = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let pins: Vec<Option<usize>> = if cpus.is_empty() {
            vec![None]
        } else {
            cpus.iter().copied().map(Some).collect()
        };
        let threads = pins
            .into_iter()
            .map(|cpu| {
                let (stalls, stop) = (stalls.clone(), stop.clone());
                std::thread::spawn(move || watch(cpu, &stalls, &stop))
            })
            .collect();
        Self {
            stalls,
            stop,
            threads,
        }
    }

    /// The stalls that overlap `[from, to]`, overlapping ones (two CPUs held off at once)
    /// merged into one.
    pub fn between(&self, from: Instant, to: Instant) -> Vec<Stall> {
        let mut found: Vec<Stall> = self
            .stalls
            .lock()
            .iter()
            .copied()
            .filter(|s| s.overlaps(from, to))
            .collect();
        found.sort_by_key(|s| s.from);
        merge(found)
    }

    /// Forgets the stalls that ended before `before` (an episode's are counted once it ends).
    pub fn forget_before(&self, before: Instant) {
        self.stalls.lock().retain(|s| s.to >= before);
    }
}

impl Drop for StallWatch {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            // A watch thread only sleeps and records; a panic there leaves nothing to clean up.
            let _ = t.join();
        }
    }
}

fn watch(cpu: Option<usize>, stalls: &Mutex<Vec<Stall>>, stop: &AtomicBool) {
    if let Some(cpu) = cpu {
        pin_this_thread(cpu);
    }
    while !stop.load(Ordering::Relaxed) {
        let asleep = Instant::now();
        std::thread::sleep(TICK);
        let woke = Instant::now();
        let due = asleep + TICK;
        if woke.duration_since(due) >= THRESHOLD {
            stalls.lock().push(Stall {
                from: due,
                to: woke,
            });
        }
    }
}

/// Pins the calling thread to `cpu` (best effort: unpinned, it still sees whole-machine stalls).
fn pin_this_thread(cpu: usize) {
    if let Some(set) = crate::supervisor::cpu_set(&[cpu]) {
        // SAFETY: `set` is a valid cpu_set_t of the size passed; pid 0 is the calling thread.
        unsafe { libc::sched_setaffinity(0, std::mem::size_of_val(&set), &set) };
    }
}

/// Sorted stalls with the overlapping ones merged.
fn merge(sorted: Vec<Stall>) -> Vec<Stall> {
    let mut out: Vec<Stall> = Vec::with_capacity(sorted.len());
    for s in sorted {
        match out.last_mut() {
            Some(last) if s.from <= last.to => last.to = last.to.max(s.to),
            _ => out.push(s),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overlapping_stalls_count_once_and_separate_ones_apart() {
        let t0 = Instant::now();
        let at = |a: u64, b: u64| Stall {
            from: t0 + Duration::from_millis(a),
            to: t0 + Duration::from_millis(b),
        };
        let merged = merge(vec![at(0, 30), at(10, 40), at(100, 130)]);
        assert_eq!(merged, [at(0, 40), at(100, 130)]);
    }

    #[test]
    fn a_miss_is_the_machines_only_when_its_window_held_a_stall() {
        let t0 = Instant::now();
        let ms = |m: u64| t0 + Duration::from_millis(m);
        let window = |a: u64, b: u64, misses: u64| MissWindow {
            from: ms(a),
            to: ms(b),
            misses,
        };
        let stalls = [Stall {
            from: ms(400),
            to: ms(440),
        }];
        let windows = [window(0, 250, 1), window(250, 500, 2), window(500, 750, 3)];
        assert_eq!(misses_in(&windows, &stalls), 2);
        assert_eq!(misses_in(&windows, &[]), 0);
    }

    #[test]
    fn a_process_held_off_every_cpu_is_seen_as_one_stall() {
        let watch = StallWatch::start(&crate::task::allowed_cpus());
        std::thread::sleep(TICK * 4);
        // The whole process stopped for 100 ms (as a paused virtual machine would stop it),
        // by a child that continues it.
        let pid = std::process::id();
        let stopped = Instant::now();
        std::process::Command::new("sh")
            .args([
                "-c",
                &format!("kill -STOP {pid}; sleep 0.1; kill -CONT {pid}"),
            ])
            .status()
            .expect("sh ran");
        std::thread::sleep(TICK * 4);
        let seen = watch.between(stopped, Instant::now());
        let longest = seen
            .iter()
            .map(|s| s.to.duration_since(s.from))
            .max()
            .unwrap_or_default();
        assert!(
            longest >= Duration::from_millis(60),
            "the stop was not seen: {seen:?}"
        );
        assert!(
            seen.len() <= 2,
            "more stalls than the stop explains: {seen:?}"
        );
    }
}
