//! The loop closure on a thread of its own, as Cartographer runs its constraint search and its
//! optimisation in the background (Hess et al. 2016, §V): the per-scan update hands each
//! keyframe over and goes on, and never waits for a search or an optimisation unless the
//! worker falls [`QUEUE_KEYFRAMES`] keyframes behind.
//!
//! The local SLAM never reads the loop closure back (its frame stays undisturbed), so the
//! loop closure is a function of the keyframes alone, taken in order: once
//! [`Closer::finish`] has joined the worker, its graph, closures and map are exactly those of
//! the same keyframes run inline, whatever the threads' timing was. Before that, a query sees
//! the graph as far as the worker has got, except [`Closer::snapshot_at`], which waits for the
//! worker to reach the keyframe it names: what the closed loop moves into is the same with
//! and without the thread.

use crate::SlamParams;
use crate::loop_closure::{LoopCloser, Snapshot};
use odoless_robot::Pose2;
use odoless_robot::nalgebra::Point2;
use std::sync::mpsc::{self, SyncSender};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;

/// How many keyframes may wait for the worker before the update waits for it.
pub const QUEUE_KEYFRAMES: usize = 64;

/// One inserted scan handed to the loop closure (see [`LoopCloser::add_keyframe`]).
#[derive(Debug)]
pub(crate) struct KeyframeData {
    pub scan: usize,
    pub local: Pose2,
    pub points: Vec<Point2<f64>>,
    pub surface: Vec<Point2<f64>>,
    pub sparse: Vec<Point2<f64>>,
    pub fit: f64,
}

impl KeyframeData {
    fn add_to(self, closer: &mut LoopCloser) {
        closer.add_keyframe(
            self.scan,
            self.local,
            self.points,
            self.surface,
            self.sparse,
            self.fit,
        );
    }
}

/// The loop closure, inline or on its worker thread (`loop_closure.worker_thread`).
pub(crate) struct Closer {
    shared: Arc<Shared>,
    worker: Option<(SyncSender<KeyframeData>, JoinHandle<()>)>,
}

/// The graph, and a signal the worker raises after each keyframe it has taken in.
struct Shared {
    closer: Mutex<LoopCloser>,
    progress: Condvar,
}

impl std::fmt::Debug for Closer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Closer")
            .field("threaded", &self.worker.is_some())
            .field("stats", &self.lock().stats())
            .finish()
    }
}

impl Closer {
    /// A loop closure for `params`, on a worker thread when `loop_closure.worker_thread` is
    /// set (and the thread can be started; inline otherwise).
    pub fn new(params: &SlamParams) -> Self {
        let shared = Arc::new(Shared {
            closer: Mutex::new(LoopCloser::new(params)),
            progress: Condvar::new(),
        });
        let worker = if params.loop_closure.worker_thread {
            let (tx, rx) = mpsc::sync_channel::<KeyframeData>(QUEUE_KEYFRAMES);
            let graph = Arc::clone(&shared);
            std::thread::Builder::new()
                .name("loop-closure".into())
                .spawn(move || {
                    for keyframe in rx {
                        let closer = graph.closer.lock();
                        keyframe.add_to(&mut closer.unwrap_or_else(PoisonError::into_inner));
                        graph.progress.notify_all();
                    }
                })
                .ok()
                .map(|handle| (tx, handle))
        } else {
            None
        };
        Self { shared, worker }
    }

    fn lock(&self) -> MutexGuard<'_, LoopCloser> {
        self.shared
            .closer
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
    }

    /// Hands a keyframe over (runs it at once when inline). If the worker has gone (it
    /// panicked), the keyframe runs inline.
    pub fn add_keyframe(&mut self, keyframe: KeyframeData) {
        let keyframe = match &self.worker {
            Some((tx, _)) => match tx.send(keyframe) {
                Ok(()) => return,
                Err(mpsc::SendError(k)) => {
                    self.join();
                    k
                }
            },
            None => keyframe,
        };
        keyframe.add_to(&mut self.lock());
    }

    /// Waits for the worker to take in every keyframe handed over, and stops it; later
    /// keyframes run inline.
    fn join(&mut self) {
        if let Some((tx, handle)) = self.worker.take() {
            drop(tx);
            // A panic on the worker left the graph as it was before the keyframe it was on.
            let _ = handle.join();
        }
    }

    /// Joins the worker and runs the last optimisation ([`LoopCloser::finish`]).
    pub fn finish(&mut self) -> bool {
        self.join();
        self.lock().finish()
    }

    /// Makes the loop closure leave a snapshot after each optimisation.
    pub fn want_snapshots(&mut self) {
        self.lock().want_snapshots();
    }

    /// Waits until the worker has taken in `keyframes` keyframes, then takes the newest
    /// snapshot of an optimisation with at most that many ([`LoopCloser::take_snapshot`]):
    /// the same answer inline and threaded. If the worker has gone (it panicked), the
    /// keyframes it dropped never arrive: the wait ends and the graph answers as it is.
    pub fn snapshot_at(&mut self, keyframes: usize) -> Option<Snapshot> {
        let mut closer = self.lock();
        while closer.keyframes() < keyframes {
            let Some((_, handle)) = &self.worker else {
                break;
            };
            if handle.is_finished() {
                break;
            }
            let wait = std::time::Duration::from_millis(50);
            closer = match self.shared.progress.wait_timeout(closer, wait) {
                Ok((c, _)) => c,
                Err(poisoned) => poisoned.into_inner().0,
            };
        }
        closer.take_snapshot(keyframes)
    }

    /// Reads the loop closure as far as the worker has got.
    pub fn read<R>(&self, f: impl FnOnce(&LoopCloser) -> R) -> R {
        f(&self.lock())
    }
}

impl Drop for Closer {
    fn drop(&mut self) {
        self.join();
    }
}
