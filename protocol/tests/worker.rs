//! The wake-up loop: its handler runs once before any wait, then on every notification of
//! an input, and a handler's own bounded wait returns on its timeout.

use std::time::{Duration, Instant};

mod common;

use coi_protocol::{Deployment, WaitError, Wake, Worker};

/// Ends the loop from the handler.
#[derive(Debug)]
enum Ended {
    Done(Vec<(Wake, Option<u64>)>),
    Wait(WaitError),
}

impl From<WaitError> for Ended {
    fn from(e: WaitError) -> Self {
        Ended::Wait(e)
    }
}

impl From<coi_protocol::PortError> for Ended {
    fn from(e: coi_protocol::PortError) -> Self {
        panic!("port: {e}")
    }
}

#[test]
fn the_handler_starts_before_any_wait_then_wakes_for_each_notification() {
    let deployment = Deployment::new(&format!("t{}-worker", std::process::id())).expect("name");
    {
        let common::GoalLink { sender, goals, .. } = &common::GoalLink::open(&deployment, 2);
        let worker = Worker::new().expect("worker");
        let mut seen = Vec::new();
        let started = Instant::now();
        let ended = worker.serve(&[goals], |worker, wake| {
            goals.drain_events()?;
            let goal = goals.latest()?.map(|g| g.seq);
            seen.push((wake, goal));
            match seen.len() {
                1 => {
                    // A handler's own wait ends on its timeout when nothing comes.
                    let t = Instant::now();
                    assert_eq!(worker.wait_for(Duration::from_millis(30))?, Wake::Woken);
                    assert!(
                        t.elapsed() >= Duration::from_millis(25),
                        "{:?}",
                        t.elapsed()
                    );
                    sender.send_with(|g| g.seq = 7)?;
                    Ok(())
                }
                _ if goal.is_some() => Err(Ended::Done(std::mem::take(&mut seen))),
                _ => Ok(()),
            }
        });
        let seen = match ended {
            Err(Ended::Done(seen)) => seen,
            Err(Ended::Wait(e)) => panic!("the wait failed: {e}"),
            Ok(()) => panic!("the loop ended by a termination signal"),
        };
        assert_eq!(seen[0], (Wake::Started, None), "{seen:?}");
        assert_eq!(
            *seen.last().expect("a wake"),
            (Wake::Woken, Some(7)),
            "{seen:?}"
        );
        // Woken by the notification, not by the heartbeat period that also wakes it.
        assert!(
            started.elapsed() < coi_protocol::Heartbeat::PERIOD,
            "{:?}",
            started.elapsed()
        );
    }
    assert_eq!(deployment.release().ok(), Some(true));
}
