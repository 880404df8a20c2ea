//! The commands that run one session per core (`coi collect`, `coi eval`) share this: a
//! queue of jobs on a few threads, and a progress bar in frames.

use std::collections::VecDeque;
use std::io::IsTerminal;
use std::time::Duration;

use indicatif::{ProgressBar, ProgressStyle};
use parking_lot::Mutex;

/// How often the calling thread refreshes the progress while the workers run.
const TICK: Duration = Duration::from_millis(250);

/// A bar counting frames up to `total`, labelled `label`; hidden when stderr is not a
/// terminal (CI, a log file), where the commands print a line per finished job instead.
pub fn frames_bar(label: &str, total: u64) -> ProgressBar {
    if !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{{spinner}} {label} [{{bar:30}}] {{human_pos}}/{{human_len}} frames {{per_sec}} ETA {{eta}} | {{msg}}"
        ))
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar
}

/// Runs `work(item, worker)` for every item, in queue order, on `jobs` threads (`worker` is
/// the thread's index, for names that must not collide). `each` sees every result as it
/// comes; `tick` runs on the calling thread every 250 ms while they work. The first error
/// stops the workers from taking more items and is returned once the running ones end.
pub fn run_queue<T, R>(
    items: Vec<T>,
    jobs: usize,
    work: impl Fn(T, usize) -> anyhow::Result<R> + Sync,
    each: impl Fn(&R) + Sync,
    tick: impl Fn(),
) -> anyhow::Result<Vec<R>>
where
    T: Send,
    R: Send,
{
    let threads = jobs.max(1).min(items.len());
    let queue = Mutex::new(items.into_iter().collect::<VecDeque<_>>());
    let results = Mutex::new(Vec::new());
    let failure: Mutex<Option<anyhow::Error>> = Mutex::new(None);
    std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|worker| {
                let (queue, results, failure, work, each) =
                    (&queue, &results, &failure, &work, &each);
                scope.spawn(move || {
                    loop {
                        let Some(item) = queue.lock().pop_front() else {
                            return;
                        };
                        match work(item, worker) {
                            Ok(r) => {
                                each(&r);
                                results.lock().push(r);
                            }
                            Err(e) => {
                                failure.lock().get_or_insert(e);
                                queue.lock().clear();
                                return;
                            }
                        }
                    }
                })
            })
            .collect();
        while !workers.iter().all(|w| w.is_finished()) {
            std::thread::sleep(TICK);
            tick();
        }
    });
    match failure.into_inner() {
        Some(e) => Err(e),
        None => Ok(results.into_inner()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    #[test]
    fn runs_every_item_once() -> anyhow::Result<()> {
        let seen = AtomicUsize::new(0);
        let mut out = run_queue(
            (0..20).collect(),
            2,
            |i: u32, _| Ok(i * 2),
            |_| {
                seen.fetch_add(1, Ordering::Relaxed);
            },
            || {},
        )?;
        out.sort();
        assert_eq!(out, (0..20).map(|i| i * 2).collect::<Vec<_>>());
        assert_eq!(seen.load(Ordering::Relaxed), 20);
        Ok(())
    }

    #[test]
    fn first_error_stops_the_queue() {
        let started = AtomicUsize::new(0);
        let r = run_queue(
            (0..100).collect(),
            1,
            |i: u32, _| {
                started.fetch_add(1, Ordering::Relaxed);
                if i == 3 {
                    anyhow::bail!("job {i} failed")
                }
                Ok(i)
            },
            |_| {},
            || {},
        );
        assert_eq!(
            r.err().map(|e| e.to_string()).as_deref(),
            Some("job 3 failed")
        );
        assert_eq!(started.load(Ordering::Relaxed), 4);
    }
}
