//! [`RunSink`]: where a run's data goes as it is produced, scan by scan — the recorder
//! ([`super::record::Recorder`]) and the live view ([`crate::live::LiveView`]) both take it
//! through this one seam, so that `run`, `replay` and `drive` tap the loop at the same points
//! whatever listens. [`Sinks`] hands the same calls to several sinks.
//!
//! A sink sees the data, never the clock: what it does with a stamp is its own (the recorder
//! writes it as the message's log time, the live view as its publish time).

use super::record::{RecordError, Setup};
use crate::nav::Navigator;
use odoless_robot::{LaserSpec, Pose2, Scan, WheelCmd};
use odoless_slam::Map;

/// Takes a run's data as the loop produces it. Every method but [`RunSink::scan`] and
/// [`RunSink::estimate`] does nothing unless a sink needs it.
pub trait RunSink {
    /// The run's setup, before the first scan.
    fn setup(&mut self, _setup: &Setup) -> Result<(), RecordError> {
        Ok(())
    }
    /// A scan as the laser delivered it.
    fn scan(&mut self, spec: &LaserSpec, scan: &Scan) -> Result<(), RecordError>;
    /// A wheel command, stamped with the last scan's time.
    fn wheels(&mut self, _t_s: f64, _cmd: &WheelCmd) -> Result<(), RecordError> {
        Ok(())
    }
    /// The SLAM's estimate of the last scan's pose (map frame).
    fn estimate(&mut self, t_s: f64, pose: &Pose2) -> Result<(), RecordError>;
    /// The simulator's true pose of the last scan.
    fn truth(&mut self, _t_s: f64, _pose: &Pose2) -> Result<(), RecordError> {
        Ok(())
    }
    /// The map after a scan: the sink decides whether it is due (maps are large).
    fn map_if_due(&mut self, _t_s: f64, _map: &Map) -> Result<(), RecordError> {
        Ok(())
    }
    /// The map as the run left it, stamped with its last scan: always taken.
    fn final_map(&mut self, _t_s: f64, _map: &Map) -> Result<(), RecordError> {
        Ok(())
    }
    /// The loop's state after a scan (path, tree, goals, footprint, movers).
    fn navigation(&mut self, _t_s: f64, _nav: &Navigator) -> Result<(), RecordError> {
        Ok(())
    }
}

/// Several sinks taking the same calls in order; the first error ends a call.
#[derive(Default)]
pub struct Sinks<'a> {
    sinks: Vec<&'a mut dyn RunSink>,
}

impl<'a> Sinks<'a> {
    /// No sink yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a sink.
    pub fn push(&mut self, sink: &'a mut dyn RunSink) {
        self.sinks.push(sink);
    }

    /// Adds a sink when there is one.
    pub fn push_some<S: RunSink>(&mut self, sink: Option<&'a mut S>) {
        if let Some(s) = sink {
            self.sinks.push(s);
        }
    }

    /// Whether no sink was added.
    pub fn is_empty(&self) -> bool {
        self.sinks.is_empty()
    }

    fn each(
        &mut self,
        mut f: impl FnMut(&mut dyn RunSink) -> Result<(), RecordError>,
    ) -> Result<(), RecordError> {
        self.sinks.iter_mut().try_for_each(|s| f(&mut **s))
    }
}

impl RunSink for Sinks<'_> {
    fn setup(&mut self, setup: &Setup) -> Result<(), RecordError> {
        self.each(|s| s.setup(setup))
    }
    fn scan(&mut self, spec: &LaserSpec, scan: &Scan) -> Result<(), RecordError> {
        self.each(|s| s.scan(spec, scan))
    }
    fn wheels(&mut self, t_s: f64, cmd: &WheelCmd) -> Result<(), RecordError> {
        self.each(|s| s.wheels(t_s, cmd))
    }
    fn estimate(&mut self, t_s: f64, pose: &Pose2) -> Result<(), RecordError> {
        self.each(|s| s.estimate(t_s, pose))
    }
    fn truth(&mut self, t_s: f64, pose: &Pose2) -> Result<(), RecordError> {
        self.each(|s| s.truth(t_s, pose))
    }
    fn map_if_due(&mut self, t_s: f64, map: &Map) -> Result<(), RecordError> {
        self.each(|s| s.map_if_due(t_s, map))
    }
    fn final_map(&mut self, t_s: f64, map: &Map) -> Result<(), RecordError> {
        self.each(|s| s.final_map(t_s, map))
    }
    fn navigation(&mut self, t_s: f64, nav: &Navigator) -> Result<(), RecordError> {
        self.each(|s| s.navigation(t_s, nav))
    }
}
