//! Where scratches are planned: in the tick (one spot a tick, for the simulated clock) or on
//! a worker thread (the real clock), and the planning [`Job`] that goes out and comes back.

use std::sync::Arc;
use std::thread::JoinHandle;

use crossbeam_channel::{Receiver, Sender};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::{IdleLayer, Side};
use crate::behavior::path::LimbPath;
use crate::behavior::scratch::{Reject, ScratchStyle, Scratcher, Spot};
use crate::puppet::Puppet;

/// Spots tried (in the tick, one a tick) before a scratch is given up.
const MAX_SPOT_TRIES: u32 = 24;

impl IdleLayer {
    /// Plans scratches on a worker thread from now on, so no tick waits for a plan (for the
    /// real clock; a plan then starts when it is ready, not at a set tick). Spawns the thread.
    pub fn plan_in_background(&mut self, config: Arc<Puppet>) -> std::io::Result<()> {
        if !matches!(self.planner, Some(Planner::Inline(_))) {
            return Ok(());
        }
        // The scratcher goes to the thread only once it runs: if it cannot be spawned, planning
        // stays in the tick.
        let (give_tx, give_rx) = crossbeam_channel::bounded::<Box<Scratcher>>(1);
        let (jobs_tx, jobs_rx) = crossbeam_channel::bounded::<Box<Job>>(1);
        let (done_tx, done_rx) = crossbeam_channel::bounded::<Box<Job>>(1);
        let thread = std::thread::Builder::new().name("flinch-planner".into()).spawn(move || {
            let Ok(mut scratcher) = give_rx.recv() else { return };
            for mut job in &jobs_rx {
                while !job.step(&mut scratcher, &config) {}
                if done_tx.send(job).is_err() {
                    break;
                }
            }
        })?;
        if let Some(Planner::Inline(scratcher)) = self.planner.take() {
            // The thread waits for it on a channel of one: this cannot block or fail.
            let _ = give_tx.send(scratcher);
        }
        self.planner =
            Some(Planner::Worker(Worker { jobs: Some(jobs_tx), done: done_rx, thread: Some(thread) }));
        Ok(())
    }

    /// Whether scratches are planned on the worker thread.
    #[must_use]
    pub fn plans_in_background(&self) -> bool {
        matches!(self.planner, Some(Planner::Worker(_)))
    }
}

/// Where scratches are planned.
pub(super) enum Planner {
    /// In the tick, one spot a tick.
    Inline(Box<Scratcher>),
    /// On a worker thread.
    Worker(Worker),
}

/// The planning thread: jobs go out on `jobs` and come back on `done`.
pub(super) struct Worker {
    pub(super) jobs: Option<Sender<Box<Job>>>,
    pub(super) done: Receiver<Box<Job>>,
    thread: Option<JoinHandle<()>>,
}

impl Drop for Worker {
    fn drop(&mut self) {
        // Closing the channel ends the worker after its current job.
        drop(self.jobs.take());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// One scratch to plan: the pose it starts from, its own generator, and what came of it.
pub(super) struct Job {
    pub(super) commanded: Vec<f64>,
    pub(super) arm: Side,
    pub(super) style: ScratchStyle,
    pub(super) rng: ChaCha8Rng,
    /// Spots tried and rejected.
    pub(super) tries: u32,
    pub(super) spot: Option<Spot>,
    pub(super) path: Box<LimbPath>,
}

impl Job {
    /// Tries one more spot: picked at random and planned into the path. `true` when the job is
    /// done (planned, or out of tries).
    pub(super) fn step(&mut self, scratcher: &mut Scratcher, config: &Puppet) -> bool {
        match self.try_spot(scratcher, config) {
            Ok(spot) => {
                self.spot = Some(spot);
                true
            }
            Err(_) => {
                self.tries += 1;
                self.tries >= MAX_SPOT_TRIES
            }
        }
    }

    fn try_spot(&mut self, scratcher: &mut Scratcher, config: &Puppet) -> Result<Spot, Reject> {
        let candidates = &Scratcher::CANDIDATES;
        let segment = candidates[self.rng.random_range(0..candidates.len())];
        let spot = scratcher
            .pick_spot(config, &self.commanded, segment, self.style.stroke_m, &mut self.rng)
            .ok_or(Reject::Covered)?;
        scratcher.plan(config, &self.commanded, self.arm.arm(), &spot, &self.style, &mut self.path)?;
        Ok(spot)
    }
}
