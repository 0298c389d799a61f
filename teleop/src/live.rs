//! `teleop run --live [ADDR]`: the run as it goes, over the Foxglove WebSocket protocol
//! ([`ws`]). `teleop` joins the run's Zenoh session as one more peer and subscribes to
//! the samples the two sides publish (`teleop/<run>/m2s/tx`, `s2m/tx`): each carries
//! its side's state, the delay it measured and its safe mode, at its step's stamp. It
//! takes one sample per side every `1 / rate` of run time, adds the simulated
//! delay-free target at that stamp and the error from it, and sends each as CDR
//! messages on the channels of [`LiveRow`]'s topics. The sides do not know it is
//! there: their publishers drop rather than wait, and nothing here answers them.

pub mod ws;

use crate::Failure;
use anyhow::anyhow;
use common::output::topics::{Topic, Topics};
use common::target::TargetPoint;
use common::wire::{decode, Message};
use common::Sample;
use runtime::keys::{Direction, Keys};
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use zenoh::Wait;

/// The flags of the live view (`teleop run`).
#[derive(Debug, Clone, clap::Args)]
pub struct LiveArgs {
    /// Serve the run live over the Foxglove WebSocket protocol at ADDR (see the book,
    /// "Looking at a run"); open ws://ADDR in Foxglove.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    pub live: Option<SocketAddr>,
    /// Messages per side and second of run time on the live view.
    #[arg(long, default_value_t = 100.0, value_parser = parse_rate)]
    pub live_rate: f64,
}

fn parse_rate(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(hz) if hz > 0.0 && hz <= 10_000.0 => Ok(hz),
        _ => Err(format!("`{text}`: a rate in Hz, more than 0 and at most 10000")),
    }
}

/// One side's sample on the live view: `x`, `v` the side's state at `t_s` as it sent
/// it, `force_sent` the force its sample carries (the operator's `Fhext` from the
/// master, `Fe` from the slave), `x_r` the simulated delay-free target's position at
/// `t_s` and `e = x - x_r` (the trace's `exm`/`exs`), `age_in_s` the delay the side
/// measured on its incoming direction, `safe` and `epoch` its safe mode and predictor epoch.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LiveRow {
    pub t_s: f64,
    pub x: f64,
    pub v: f64,
    pub force_sent: f64,
    pub x_r: f64,
    pub e: f64,
    pub age_in_s: f64,
    pub safe: bool,
    pub epoch: u32,
}

impl Topics for LiveRow {
    const TOPICS: &'static [Topic<Self>] = &[
        common::topic!(LiveRow, "state", "teleop/msg/LiveState"; F64 x, F64 v, F64 force_sent),
        common::topic!(LiveRow, "error", "teleop/msg/LiveError"; F64 x_r, F64 e),
        common::topic!(LiveRow, "delay", "teleop/msg/LiveDelay"; F64 age_in_s),
        common::topic!(LiveRow, "safe", "teleop/msg/LiveSafe"; Bool safe, U32 epoch),
    ];
    fn log_time_ns(&self) -> i64 {
        (self.t_s * 1e9).round() as i64
    }
}

/// The channels: `/master/<topic>` with ids 1, 2, ..., then `/slave/<topic>`.
pub fn channels() -> Vec<ws::Channel> {
    let mut out = Vec::new();
    for side in ["master", "slave"] {
        for t in LiveRow::TOPICS {
            out.push(ws::Channel {
                id: out.len() as u32 + 1,
                topic: format!("/{side}/{}", t.name),
                encoding: "cdr".into(),
                schema_name: t.schema.into(),
                schema: t.schema_text(),
                schema_encoding: "ros2msg".into(),
            });
        }
    }
    out
}

/// Picks one sample per side per period of run time, on the grid `k * period`.
#[derive(Debug, Clone, Copy)]
pub struct Downsample {
    period_ns: i64,
    next_ns: i64,
}

impl Downsample {
    pub fn new(rate_hz: f64) -> Self {
        Self { period_ns: ((1e9 / rate_hz).round() as i64).max(1), next_ns: i64::MIN }
    }

    /// Whether the sample stamped `stamp_ns` goes out (then none before the next period).
    pub fn take(&mut self, stamp_ns: i64) -> bool {
        if stamp_ns < self.next_ns {
            return false;
        }
        self.next_ns = (stamp_ns.div_euclid(self.period_ns) + 1) * self.period_ns;
        true
    }
}

/// The live row of a side's sample, with the target at its step.
pub fn row(s: &Sample, master: bool, target: Option<&TargetPoint>) -> LiveRow {
    let x_r = target.map_or(f64::NAN, |t| if master { t.xm } else { t.xs });
    let q = s.first();
    LiveRow {
        t_s: s.stamp_ns as f64 * 1e-9,
        x: q.x,
        v: q.v,
        force_sent: q.force,
        x_r,
        e: q.x - x_r,
        age_in_s: if s.delay_in_ns < 0 { f64::NAN } else { s.delay_in_ns as f64 * 1e-9 },
        safe: s.sync.safe,
        epoch: s.sync.epoch,
    }
}

/// A running live view, for each scheme's run to feed ([`Feed`]).
#[derive(Debug, Clone)]
pub struct LiveView {
    /// Where the server listens.
    pub addr: SocketAddr,
    pub publisher: ws::Publisher,
    /// The simulated delay-free target at every step.
    pub target: Arc<Vec<TargetPoint>>,
    pub step_ns: i64,
    pub rate_hz: f64,
}

impl LiveView {
    /// Starts the server at `args.live`, if given, for `scenario`'s runs.
    pub fn start(args: &LiveArgs, scenario: &common::scenario::Scenario) -> Result<Option<LiveView>, Failure> {
        let Some(addr) = args.live else { return Ok(None) };
        let server = ws::Server::start(addr, channels()).map_err(Failure::Input)?;
        tracing::info!("live view: open ws://{} in Foxglove (Foxglove WebSocket)", server.addr);
        let target = Arc::new(common::sim::simulate_target(scenario, 0));
        Ok(Some(LiveView {
            addr: server.addr,
            publisher: server.publisher(),
            target,
            step_ns: scenario.step_ns,
            rate_hz: args.live_rate,
        }))
    }

    /// Feeds it from the run whose processes listen at `endpoints`.
    pub fn feed(&self, endpoints: &[String], run: &str) -> Result<Feed, Failure> {
        Feed::start(endpoints, run, self.target.clone(), self.step_ns, self.rate_hz, self.publisher.clone())
    }
}

/// The live view of one scheme's run: a Zenoh session subscribed to both sides' samples,
/// feeding the server; closed when dropped.
pub struct Feed {
    session: Option<zenoh::Session>,
    _subs: Vec<zenoh::pubsub::Subscriber<()>>,
}

impl std::fmt::Debug for Feed {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.debug_struct("Feed").finish_non_exhaustive()
    }
}

impl Feed {
    /// Joins run `run` through `endpoints` (the run's processes) and feeds `publisher`
    /// at `rate_hz` per side; `target` is the simulated target at every step.
    pub fn start(
        endpoints: &[String],
        run: &str,
        target: Arc<Vec<TargetPoint>>,
        step_ns: i64,
        rate_hz: f64,
        publisher: ws::Publisher,
    ) -> Result<Feed, Failure> {
        let zenoh_args = runtime::net::ZenohArgs {
            listen: Vec::new(),
            connect: endpoints.to_vec(),
            config: None,
            multicast_scouting: false,
        };
        let config = zenoh_args.config().map_err(Failure::Input)?;
        let session =
            zenoh::open(config).wait().map_err(|e| anyhow!("live view: cannot open the Zenoh session: {e}"))?;
        let keys = Keys::new(run).map_err(Failure::Input)?;
        let mut subs = Vec::new();
        for (dir, master) in [(Direction::M2s, true), (Direction::S2m, false)] {
            let (target, publisher) = (target.clone(), publisher.clone());
            let first_channel = if master { 1 } else { 1 + LiveRow::TOPICS.len() as u32 };
            let down = Mutex::new(Downsample::new(rate_hz));
            let sub = session
                .declare_subscriber(keys.tx(dir))
                .callback(move |sample| {
                    let Ok(Message::Master(s) | Message::Slave(s)) = decode(&sample.payload().to_bytes()) else {
                        return;
                    };
                    if !down.lock().unwrap_or_else(|e| e.into_inner()).take(s.stamp_ns) {
                        return;
                    }
                    let k = usize::try_from(s.stamp_ns / step_ns.max(1)).ok();
                    let live = row(&s, master, k.and_then(|k| target.get(k)));
                    let t = u64::try_from(live.log_time_ns()).unwrap_or(0);
                    for (i, topic) in LiveRow::TOPICS.iter().enumerate() {
                        let mut payload = Vec::with_capacity(64);
                        topic.encode(&live, &mut payload);
                        publisher.send(first_channel + i as u32, t, payload);
                    }
                })
                .wait()
                .map_err(|e| anyhow!("live view: cannot subscribe: {e}"))?;
            subs.push(sub);
        }
        Ok(Feed { session: Some(session), _subs: subs })
    }
}

impl Drop for Feed {
    fn drop(&mut self) {
        self._subs.clear();
        if let Some(s) = self.session.take() {
            let _ = s.close().wait();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn downsampling_takes_the_first_sample_of_each_period() {
        let mut d = Downsample::new(100.0);
        let taken: Vec<i64> = (0..35).map(|k| k * 1_000_000).filter(|&t| d.take(t)).collect();
        assert_eq!(taken, [0, 10_000_000, 20_000_000, 30_000_000]);
        // A gap (lost samples) resumes on the grid: 47 ms, then 50 ms.
        let mut d = Downsample::new(100.0);
        let taken: Vec<i64> = [0, 47, 48, 50, 51].iter().map(|ms| ms * 1_000_000).filter(|&t| d.take(t)).collect();
        assert_eq!(taken, [0, 47_000_000, 50_000_000]);
    }

    #[test]
    fn channels_are_numbered_from_one_with_their_schemas() {
        let c = channels();
        assert_eq!(c.len(), 8);
        assert_eq!((c[0].id, c[0].topic.as_str()), (1, "/master/state"));
        assert_eq!(
            (c[5].id, c[5].topic.as_str(), c[5].schema.as_str()),
            (6, "/slave/error", "float64 x_r\nfloat64 e\n")
        );
        assert!(parse_rate("0").is_err() && parse_rate("x").is_err() && parse_rate("250").is_ok());
    }

    /// The `topic.field` paths of a Foxglove layout's plots.
    fn layout_paths(layout: &str) -> Vec<(String, String)> {
        let v: serde_json::Value = serde_json::from_str(layout).unwrap();
        let plots = v["configById"].as_object().unwrap().values();
        let paths = plots.flat_map(|p| p["paths"].as_array().unwrap().iter().map(|p| p["value"].as_str().unwrap()));
        paths.map(|p| p.rsplit_once('.').map(|(t, f)| (t.to_string(), f.to_string())).unwrap()).collect()
    }

    /// The shipped layouts plot fields that exist: the live channels', and the
    /// recording topics' (for the schemes of paper-nominal).
    #[test]
    fn the_shipped_layouts_name_existing_topics_and_fields() {
        let live = channels();
        for (topic, field) in layout_paths(include_str!("../../docs/foxglove-live.json")) {
            let c = live.iter().find(|c| c.topic == topic).unwrap_or_else(|| panic!("no live channel {topic}"));
            assert!(c.schema.lines().any(|l| l.split_whitespace().nth(1) == Some(&field)), "{topic}.{field}");
        }
        use common::output::TraceRow;
        for (topic, field) in layout_paths(include_str!("../../docs/foxglove-recording.json")) {
            let (scheme, name) = topic[1..].split_once('/').unwrap();
            assert!(["proposed", "no-prediction"].contains(&scheme), "{topic}");
            let t = TraceRow::TOPICS.iter().find(|t| t.name == name).unwrap_or_else(|| panic!("no topic {topic}"));
            assert!(t.fields.iter().any(|f| f.name == field), "{topic}.{field}");
        }
    }
}
