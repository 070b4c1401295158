//! The live view: a Foxglove WebSocket server (the Foxglove SDK's, `foxglove.sdk.v1`
//! subprotocol) that serves a run while it runs, as a [`RunSink`] beside or instead of the
//! recorder. Open it in the Foxglove app (Open connection → Foxglove WebSocket →
//! `ws://localhost:8765`) with `foxglove/odoless-layout.json`.
//!
//! Topics (all stamped with scan time, not wall time):
//!
//! | topic | schema | when |
//! |---|---|---|
//! | `/scan` | `foxglove.LaserScan`, frame `laser` | every scan, at most [`STREAM_RATE_HZ`] a wall second |
//! | `/tf` | `foxglove.FrameTransforms`: `map` → `base_link` (estimate), `base_link` → `laser`, `map` → `truth` (simulator) | as `/scan`, one message |
//! | `/map` | `foxglove.Grid`, frame `map`, field `occupancy` (255 occupied) | every [`MAP_PERIOD_S`] of scan time (at most every [`MAP_MIN_WALL_PERIOD`]), and at the end |
//! | `/odoless/movers` | `foxglove.SceneUpdate`, frame `map` | as `/scan`, while there are movers |
//! | `/odoless/path`, `/odoless/tree`, `/odoless/goals` | `foxglove.SceneUpdate`, frame `map` | when the path or the goal changes, and every [`MAP_PERIOD_S`] |
//! | `/odoless/footprint` | `foxglove.SceneUpdate`, frame `base_link` | as the path |
//!
//! Nothing is encoded for a topic no client subscribes to, so a server nobody watches costs
//! next to nothing. The server drops the oldest messages of a client that falls more than
//! [`BACKLOG_MESSAGES`] behind rather than slowing the run.

pub mod messages;

use crate::logs::record::{RecordError, Setup};
use crate::logs::sink::RunSink;
use crate::nav::Navigator;
use foxglove::messages::{FrameTransforms, Grid, LaserScan, SceneEntity, SceneUpdate};
use foxglove::{Channel, Context, Encode, WebSocketServer, WebSocketServerHandle};
use odoless_robot::{LaserSpec, Pose2, Scan};
use odoless_slam::Map;
use std::sync::Arc;

/// Scan time between two maps sent, s: a map is large (a 10 m arena at 1 cm is 1 MB), and
/// it changes slowly.
pub const MAP_PERIOD_S: f64 = 0.5;
/// Wall time between two maps sent, at least: a run at full speed makes [`MAP_PERIOD_S`] of
/// scan time in a few tens of milliseconds, and a map a client cannot look at in that time is
/// only load. The only wall clock here: it decides what is sent, never what is computed.
pub const MAP_MIN_WALL_PERIOD: std::time::Duration = std::time::Duration::from_millis(500);
/// The most messages a second of wall time that a stream sent with every scan (`/scan`, `/tf`,
/// `/odoless/movers`) sends, sustained: a run at real time (40 Hz) or at 2× sends every
/// scan, and a faster one what a person can watch. At full speed, a client sent every scan
/// (about 1200 a second on paper-arena) took 17 % more of the run's wall time on this 2-core
/// machine: the server's and the client's wake-ups, not the run's own work (which encodes
/// only what goes out).
pub const STREAM_RATE_HZ: f64 = 100.0;
/// How many messages of a stream may go out at once above [`STREAM_RATE_HZ`].
pub const STREAM_BURST: f64 = 5.0;
/// Messages queued per client before the oldest are dropped: 25 s of scans at 40 Hz.
pub const BACKLOG_MESSAGES: usize = 8192;
/// How long [`LiveView::wait_for_subscriber`] waits after the first subscription for the
/// rest of a client's.
pub const SUBSCRIPTIONS_SETTLE: std::time::Duration = std::time::Duration::from_millis(100);
/// The default port, Foxglove's.
pub const DEFAULT_PORT: u16 = 8765;
/// The scan topic.
pub const SCAN_TOPIC: &str = "/scan";
/// The map topic.
pub const MAP_TOPIC: &str = "/map";
/// The frames topic.
pub const TF_TOPIC: &str = "/tf";

/// Why the live view could not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The server could not bind or start.
    #[error("live view on {host}:{port}: {message}")]
    Start {
        /// The address asked for.
        host: String,
        /// The port asked for.
        port: u16,
        /// What the SDK said.
        message: String,
    },
}

/// A topic that encodes its messages only while a client listens.
struct Topic<T: Encode> {
    channel: Channel<T>,
    /// For a stream sent with every scan, its rate limit; `None` for the others.
    limit: Option<RateLimit>,
}

/// A token bucket: [`STREAM_BURST`] messages at once, refilled at [`STREAM_RATE_HZ`] of wall
/// time, so that a run paced at real time (whose scans the pacer may release two at a time
/// after a slow one) sends every scan and a faster one sends what a person can watch.
struct RateLimit {
    tokens: f64,
    last: Option<std::time::Instant>,
}

impl RateLimit {
    fn new() -> Self {
        Self {
            tokens: STREAM_BURST,
            last: None,
        }
    }

    /// Whether a message may go out now.
    fn available(&self) -> bool {
        self.refilled() >= 1.0
    }

    fn refilled(&self) -> f64 {
        let gained = self
            .last
            .map_or(0.0, |t| t.elapsed().as_secs_f64() * STREAM_RATE_HZ);
        (self.tokens + gained).min(STREAM_BURST)
    }

    /// Counts a message that went out.
    fn take(&mut self) {
        self.tokens = self.refilled() - 1.0;
        self.last = Some(std::time::Instant::now());
    }
}

impl<T: Encode> Topic<T> {
    fn new(ctx: &Arc<Context>, topic: &str) -> Self {
        Self {
            channel: ctx.channel_builder(topic).build::<T>(),
            limit: None,
        }
    }

    /// A topic of [`Topic::new`] rate-limited as a stream ([`RateLimit`]).
    fn stream(ctx: &Arc<Context>, topic: &str) -> Self {
        Self {
            limit: Some(RateLimit::new()),
            ..Self::new(ctx, topic)
        }
    }

    fn listened(&self) -> bool {
        self.channel.has_sinks()
    }

    /// Whether a message would go out now: a client listens and, for a stream, its rate
    /// allows it.
    fn due(&self) -> bool {
        self.listened() && self.limit.as_ref().is_none_or(RateLimit::available)
    }

    fn send(&mut self, t_s: f64, make: impl FnOnce() -> T) {
        if self.due() {
            self.channel
                .log_with_time(&make(), crate::logs::record::nanos(t_s));
            if let Some(l) = &mut self.limit {
                l.take();
            }
        }
    }
}

/// The running server and its topics.
pub struct LiveView {
    handle: Option<WebSocketServerHandle>,
    /// The topics' context: the channels live as long as it does.
    _context: Arc<Context>,
    scan: Topic<LaserScan>,
    map: Topic<Grid>,
    tf: Topic<FrameTransforms>,
    footprint: Topic<SceneUpdate>,
    path: Topic<SceneUpdate>,
    tree: Topic<SceneUpdate>,
    goals: Topic<SceneUpdate>,
    movers: Topic<SceneUpdate>,
    /// When the next map is due, s of scan time.
    next_map_s: Option<f64>,
    /// When the last map was sent, wall time.
    last_map_wall: Option<std::time::Instant>,
    /// What of the loop's scene went out last.
    scene: messages::SceneChanges,
    /// Whether the run has true poses (the simulator): the estimate's frames then wait for them.
    with_truth: bool,
    /// The estimate waiting for its true pose.
    pending_estimate: Option<Pose2>,
}

/// `map` → `base_link` at the estimate, and the laser at the robot's centre.
fn estimate_frames(t_s: f64, pose: &Pose2) -> Vec<foxglove::messages::FrameTransform> {
    vec![
        messages::transform(t_s, messages::MAP_FRAME, messages::BASE_FRAME, pose),
        messages::transform(
            t_s,
            messages::BASE_FRAME,
            messages::LASER_FRAME,
            &Pose2::identity(),
        ),
    ]
}

fn update(entity: SceneEntity) -> SceneUpdate {
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![entity],
    }
}

/// The next whole multiple of `period_s` after `t_s`.
fn next_multiple(t_s: f64, period_s: f64) -> f64 {
    ((t_s / period_s).floor() + 1.0) * period_s
}

impl LiveView {
    /// Starts the server on `host:port` (port 0: any free port; see [`LiveView::port`]). Its
    /// topics are its own (a context of its own, not the SDK's global one).
    pub fn start(host: &str, port: u16) -> Result<Self, LiveError> {
        let ctx = Context::new();
        let handle = WebSocketServer::new()
            .name("odoless")
            .bind(host, port)
            .message_backlog_size(BACKLOG_MESSAGES)
            .context(&ctx)
            .start_blocking()
            .map_err(|e| LiveError::Start {
                host: host.into(),
                port,
                message: e.to_string(),
            })?;
        Ok(Self {
            handle: Some(handle),
            scan: Topic::stream(&ctx, SCAN_TOPIC),
            map: Topic::new(&ctx, MAP_TOPIC),
            tf: Topic::stream(&ctx, TF_TOPIC),
            footprint: Topic::new(&ctx, "/odoless/footprint"),
            path: Topic::new(&ctx, "/odoless/path"),
            tree: Topic::new(&ctx, "/odoless/tree"),
            goals: Topic::new(&ctx, "/odoless/goals"),
            movers: Topic::stream(&ctx, "/odoless/movers"),
            _context: ctx,
            next_map_s: None,
            last_map_wall: None,
            scene: messages::SceneChanges::default(),
            with_truth: false,
            pending_estimate: None,
        })
    }

    /// The port the server listens on.
    pub fn port(&self) -> u16 {
        self.handle.as_ref().map_or(0, WebSocketServerHandle::port)
    }

    /// How many clients are connected.
    pub fn client_count(&self) -> usize {
        self.handle
            .as_ref()
            .map_or(0, WebSocketServerHandle::client_count)
    }

    /// Returns once a client has subscribed to a topic, and a moment later, so that the rest
    /// of its subscriptions (which a client sends together, on the server's advertisement)
    /// have arrived: what `--wait-for-client` waits for before a run starts.
    pub fn wait_for_subscriber(&self) {
        let poll = std::time::Duration::from_millis(10);
        while ![
            self.scan.listened(),
            self.map.listened(),
            self.tf.listened(),
            self.footprint.listened(),
            self.path.listened(),
            self.tree.listened(),
            self.goals.listened(),
            self.movers.listened(),
        ]
        .contains(&true)
        {
            std::thread::sleep(poll);
        }
        std::thread::sleep(SUBSCRIPTIONS_SETTLE);
    }

    /// Stops the server and waits for its tasks. The caller waits before it for the clients
    /// to take what is queued, if it wants them to.
    pub fn stop(mut self) {
        if let Some(h) = self.handle.take() {
            h.stop().wait_blocking();
        }
    }

    fn send_map(&mut self, t_s: f64, map: &Map) {
        if map.geometry().is_empty() {
            return;
        }
        self.map.send(t_s, || messages::grid(t_s, map));
        self.next_map_s = Some(next_multiple(t_s, MAP_PERIOD_S));
        self.last_map_wall = Some(std::time::Instant::now());
    }
}

impl Drop for LiveView {
    fn drop(&mut self) {
        if let Some(h) = self.handle.take() {
            h.stop().detach_all();
        }
    }
}

/// The live view never fails a run: a client that goes away only stops receiving.
impl RunSink for LiveView {
    fn setup(&mut self, _setup: &Setup) -> Result<(), RecordError> {
        Ok(())
    }

    fn scan(&mut self, spec: &LaserSpec, scan: &Scan) -> Result<(), RecordError> {
        self.scan
            .send(scan.stamp_s, || messages::laser_scan(spec, scan));
        Ok(())
    }

    fn truth(&mut self, t_s: f64, pose: &Pose2) -> Result<(), RecordError> {
        // In the simulator the truth follows each estimate: both go in one message.
        self.with_truth = true;
        let estimate = self.pending_estimate.take();
        self.tf.send(t_s, || {
            let mut transforms = estimate
                .map(|p| estimate_frames(t_s, &p))
                .unwrap_or_default();
            transforms.push(messages::transform(
                t_s,
                messages::MAP_FRAME,
                messages::TRUTH_FRAME,
                pose,
            ));
            FrameTransforms { transforms }
        });
        Ok(())
    }

    fn estimate(&mut self, t_s: f64, pose: &Pose2) -> Result<(), RecordError> {
        if self.with_truth {
            self.pending_estimate = Some(*pose);
        } else {
            self.tf.send(t_s, || FrameTransforms {
                transforms: estimate_frames(t_s, pose),
            });
        }
        Ok(())
    }

    fn map_if_due(&mut self, t_s: f64, map: &Map) -> Result<(), RecordError> {
        let wall_due = self
            .last_map_wall
            .is_none_or(|t| t.elapsed() >= MAP_MIN_WALL_PERIOD);
        if wall_due && self.next_map_s.is_none_or(|next| t_s >= next) {
            self.send_map(t_s, map);
        }
        Ok(())
    }

    fn final_map(&mut self, t_s: f64, map: &Map) -> Result<(), RecordError> {
        self.send_map(t_s, map);
        Ok(())
    }

    fn navigation(&mut self, t_s: f64, nav: &Navigator) -> Result<(), RecordError> {
        if self.movers.due() {
            let movers = nav.movers_at(t_s);
            if self.scene.movers_due(movers.is_empty()) {
                self.movers
                    .send(t_s, || update(messages::movers(t_s, &movers)));
            }
        }
        // The rest changes seldom: sent when it changes and every MAP_PERIOD_S (for a client
        // that connects late); the entities have no lifetime, so Foxglove keeps them.
        if self.scene.due(t_s, nav, MAP_PERIOD_S).is_some() {
            let footprint_m = nav.footprint_m();
            self.footprint
                .send(t_s, || update(messages::footprint(t_s, footprint_m)));
            self.goals.send(t_s, || {
                update(messages::goals(t_s, nav.goals(), nav.goal_index()))
            });
            self.path
                .send(t_s, || update(messages::path(t_s, nav.path())));
            self.tree
                .send(t_s, || update(messages::tree(t_s, nav.last_plan())));
        }
        Ok(())
    }
}
