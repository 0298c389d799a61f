//! `teleop run --live [ADDR]`: the run as it goes, over the Foxglove WebSocket protocol
//! ([`ws`]). `teleop` joins the run's Zenoh session as one more peer and subscribes to
//! the samples the two sides publish (`teleop/<run>/m2s/tx`, `s2m/tx`): each carries
//! its side's state, the delay it measured and its safe mode, at its step's stamp. It
//! takes one sample per side every `1 / rate` of run time, adds the simulated
//! delay-free target at that stamp and the error from it, and sends each as CDR
//! messages on the channels of [`LiveRow`]'s topics ([`channels`]): every topic of joint
//! 1 under `/master/` and `/slave/`, and each further joint's state and error under
//! `/master/joint<k>/` and `/slave/joint<k>/`. The sides do not know it is there: their
//! publishers drop rather than wait, and nothing here answers them.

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

/// How many of [`LiveRow`]'s topics, from the first, are a joint's (its state and its
/// error); the others (the measured delay, safe mode) are the side's, once per sample.
pub const JOINT_TOPICS: usize = 2;

/// The two sides, in channel order: the master's channels come first.
const SIDES: [&str; 2] = ["master", "slave"];

/// The channels of a run of `joints` joints, in id order from 1: joint 1's, every topic
/// of [`LiveRow`] as `/master/<topic>` (ids 1 to 4) then `/slave/<topic>` (5 to 8), the
/// channels of one joint; then for each joint `k` from 2 its first [`JOINT_TOPICS`]
/// topics as `/master/joint<k>/<topic>` then `/slave/joint<k>/<topic>` ([`channel_id`]).
pub fn channels(joints: usize) -> Vec<ws::Channel> {
    let mut out = Vec::new();
    for joint in 0..joints.max(1) {
        for side in SIDES {
            let topics = if joint == 0 { LiveRow::TOPICS } else { &LiveRow::TOPICS[..JOINT_TOPICS] };
            for t in topics {
                let topic = match joint {
                    0 => format!("/{side}/{}", t.name),
                    _ => format!("/{side}/joint{}/{}", joint + 1, t.name),
                };
                out.push(ws::Channel {
                    id: out.len() as u32 + 1,
                    topic,
                    encoding: "cdr".into(),
                    schema_name: t.schema.into(),
                    schema: t.schema_text(),
                    schema_encoding: "ros2msg".into(),
                });
            }
        }
    }
    out
}

/// The id of the channel in [`channels`] of `topic` (an index into [`LiveRow`]'s topics)
/// of joint `joint` (from 0) of the master's side (`master`) or the slave's; `None` for a
/// side's topic of a joint after the first, which has no channel.
pub fn channel_id(master: bool, joint: usize, topic: usize) -> Option<u32> {
    let side = usize::from(!master);
    let id = match joint {
        0 if topic < LiveRow::TOPICS.len() => side * LiveRow::TOPICS.len() + topic,
        0 => return None,
        _ if topic < JOINT_TOPICS => {
            2 * LiveRow::TOPICS.len() + (joint - 1) * 2 * JOINT_TOPICS + side * JOINT_TOPICS + topic
        }
        _ => return None,
    };
    u32::try_from(id + 1).ok()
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

/// The live row of joint `joint` (from 0) of a side's sample, with the joint's target
/// at its step; `None` if the sample has no such joint.
pub fn row(s: &Sample, master: bool, joint: usize, target: Option<&TargetPoint>) -> Option<LiveRow> {
    let x_r = target.map_or(f64::NAN, |t| if master { t.xm } else { t.xs });
    let q = s.joints.get(joint)?;
    Some(LiveRow {
        t_s: s.stamp_ns as f64 * 1e-9,
        x: q.x,
        v: q.v,
        force_sent: q.force,
        x_r,
        e: q.x - x_r,
        age_in_s: if s.delay_in_ns < 0 { f64::NAN } else { s.delay_in_ns as f64 * 1e-9 },
        safe: s.sync.safe,
        epoch: s.sync.epoch,
    })
}

/// One message for the server: its channel, its log time (ns of run time) and its CDR
/// payload.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveMessage {
    pub channel: u32,
    pub log_time_ns: u64,
    pub payload: Vec<u8>,
}

/// The messages of a side's sample on the channels of a run of `targets.len()` joints
/// (`targets[j]` joint `j`'s simulated target at every step of `step_ns`): joint 1's on
/// each of its side's topics, each further joint's on its state and error, in channel
/// order. Joints the sample has beyond the run's are left out.
pub fn messages(s: &Sample, master: bool, targets: &[Vec<TargetPoint>], step_ns: i64) -> Vec<LiveMessage> {
    let step = usize::try_from(s.stamp_ns / step_ns.max(1)).ok();
    let mut out = Vec::new();
    for (joint, target) in targets.iter().enumerate() {
        let Some(live) = row(s, master, joint, step.and_then(|k| target.get(k))) else { break };
        let log_time_ns = u64::try_from(live.log_time_ns()).unwrap_or(0);
        for (i, topic) in LiveRow::TOPICS.iter().enumerate() {
            let Some(channel) = channel_id(master, joint, i) else { continue };
            let mut payload = Vec::with_capacity(64);
            topic.encode(&live, &mut payload);
            out.push(LiveMessage { channel, log_time_ns, payload });
        }
    }
    out
}

/// A running live view, for each scheme's run to feed ([`Feed`]).
#[derive(Debug, Clone)]
pub struct LiveView {
    /// Where the server listens.
    pub addr: SocketAddr,
    pub publisher: ws::Publisher,
    /// Every joint's simulated delay-free target at every step, in joint order.
    pub targets: Arc<Vec<Vec<TargetPoint>>>,
    pub step_ns: i64,
    pub rate_hz: f64,
}

impl LiveView {
    /// Starts the server at `args.live`, if given, for `scenario`'s runs.
    pub fn start(args: &LiveArgs, scenario: &common::scenario::Scenario) -> Result<Option<LiveView>, Failure> {
        let Some(addr) = args.live else { return Ok(None) };
        let server = ws::Server::start(addr, channels(scenario.joint_count())).map_err(Failure::Input)?;
        tracing::info!("live view: open ws://{} in Foxglove (Foxglove WebSocket)", server.addr);
        let targets = Arc::new(common::sim::simulate_targets(scenario));
        Ok(Some(LiveView {
            addr: server.addr,
            publisher: server.publisher(),
            targets,
            step_ns: scenario.step_ns,
            rate_hz: args.live_rate,
        }))
    }

    /// Feeds it from the run whose processes listen at `endpoints`.
    pub fn feed(&self, endpoints: &[String], mode: Option<runtime::net::Mode>, run: &str) -> Result<Feed, Failure> {
        Feed::start((endpoints, mode), run, self.targets.clone(), self.step_ns, self.rate_hz, self.publisher.clone())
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
    /// at `rate_hz` per side; `targets` is every joint's simulated target at every step.
    pub fn start(
        (endpoints, mode): (&[String], Option<runtime::net::Mode>),
        run: &str,
        targets: Arc<Vec<Vec<TargetPoint>>>,
        step_ns: i64,
        rate_hz: f64,
        publisher: ws::Publisher,
    ) -> Result<Feed, Failure> {
        let zenoh_args = runtime::net::ZenohArgs { connect: endpoints.to_vec(), mode, ..Default::default() };
        let config = zenoh_args.config().map_err(Failure::Input)?;
        let session =
            zenoh::open(config).wait().map_err(|e| anyhow!("live view: cannot open the Zenoh session: {e}"))?;
        let keys = Keys::new(run).map_err(Failure::Input)?;
        let mut subs = Vec::new();
        for (dir, master) in [(Direction::M2s, true), (Direction::S2m, false)] {
            let (targets, publisher) = (targets.clone(), publisher.clone());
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
                    for m in messages(&s, master, &targets, step_ns) {
                        publisher.send(m.channel, m.log_time_ns, m.payload);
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
        let c = channels(1);
        assert_eq!(c.len(), 8);
        assert_eq!((c[0].id, c[0].topic.as_str()), (1, "/master/state"));
        assert_eq!(
            (c[5].id, c[5].topic.as_str(), c[5].schema.as_str()),
            (6, "/slave/error", "float64 x_r\nfloat64 e\n")
        );
        assert!(parse_rate("0").is_err() && parse_rate("x").is_err() && parse_rate("250").is_ok());
    }

    #[test]
    fn each_further_joint_has_its_state_and_error_on_channels_that_name_it() {
        let c = channels(3);
        let named: Vec<(u32, &str, &str)> =
            c.iter().map(|c| (c.id, c.topic.as_str(), c.schema_name.as_str())).collect();
        assert_eq!(
            named[..8],
            channels(1).iter().map(|c| (c.id, c.topic.as_str(), c.schema_name.as_str())).collect::<Vec<_>>()[..]
        );
        assert_eq!(
            named[8..],
            [
                (9, "/master/joint2/state", "teleop/msg/LiveState"),
                (10, "/master/joint2/error", "teleop/msg/LiveError"),
                (11, "/slave/joint2/state", "teleop/msg/LiveState"),
                (12, "/slave/joint2/error", "teleop/msg/LiveError"),
                (13, "/master/joint3/state", "teleop/msg/LiveState"),
                (14, "/master/joint3/error", "teleop/msg/LiveError"),
                (15, "/slave/joint3/state", "teleop/msg/LiveState"),
                (16, "/slave/joint3/error", "teleop/msg/LiveError"),
            ]
        );
        assert_eq!(c[8].schema, "float64 x\nfloat64 v\nfloat64 force_sent\n");
        // channel_id names each channel of channels(3), and no other.
        let mut ids = Vec::new();
        for joint in 0..3 {
            for master in [true, false] {
                for topic in 0..LiveRow::TOPICS.len() {
                    let Some(id) = channel_id(master, joint, topic) else {
                        assert!(joint > 0 && topic >= JOINT_TOPICS, "{joint} {topic}");
                        continue;
                    };
                    let channel = &c[id as usize - 1];
                    let side = if master { "/master/" } else { "/slave/" };
                    assert!(channel.topic.starts_with(side) && channel.topic.ends_with(LiveRow::TOPICS[topic].name));
                    ids.push(id);
                }
            }
        }
        assert_eq!(ids, (1..=16).collect::<Vec<u32>>());
    }

    /// A sample of three joints at 20 ms, joint `j`'s state `(j + 1, 10 (j + 1), 100 (j + 1))`,
    /// measured delay 5 ms, in safe mode at epoch 2.
    fn three_joints() -> Sample {
        let joint = |j: usize| {
            let k = (j + 1) as f64;
            common::sample::JointSample { x: k, v: 10.0 * k, force: 100.0 * k, words: [0.0; 6] }
        };
        Sample {
            run_id: 0,
            seq: 20,
            stamp_ns: 20_000_000,
            delay_in_ns: 5_000_000,
            sync: common::align::SyncInfo { epoch: 2, safe: true, ..Default::default() },
            joints: (0..3).map(joint).collect(),
        }
    }

    /// Joint `j`'s target at 1 ms steps: `xm = 0.5 (j + 1)`, `xs = 0.25 (j + 1)` at step 20
    /// (the sample's), zero elsewhere.
    fn targets() -> Vec<Vec<TargetPoint>> {
        let joint = |j: usize| {
            let mut t = vec![TargetPoint::default(); 30];
            let k = (j + 1) as f64;
            t[20] = TargetPoint { xm: 0.5 * k, xs: 0.25 * k, ..Default::default() };
            t
        };
        (0..3).map(joint).collect()
    }

    /// The fields of `payload` on channel `id` of `channels`, as `name=value`.
    fn fields(channels: &[ws::Channel], id: u32, payload: &[u8]) -> Vec<String> {
        let fields = common::output::topics::decode(&channels[id as usize - 1].schema, payload).unwrap();
        fields.iter().map(|(n, v)| format!("{n}={}", v.csv_text())).collect()
    }

    /// What each channel of three joints carries for [`three_joints`] from the slave.
    fn slave_fields() -> Vec<(u32, Vec<&'static str>)> {
        vec![
            (5, vec!["x=1", "v=10", "force_sent=100"]),
            (6, vec!["x_r=0.25", "e=0.75"]),
            (7, vec!["age_in_s=0.005"]),
            (8, vec!["safe=1", "epoch=2"]),
            (11, vec!["x=2", "v=20", "force_sent=200"]),
            (12, vec!["x_r=0.5", "e=1.5"]),
            (15, vec!["x=3", "v=30", "force_sent=300"]),
            (16, vec!["x_r=0.75", "e=2.25"]),
        ]
    }

    #[test]
    fn a_sample_of_three_joints_goes_on_every_joints_channels() {
        let c = channels(3);
        let got = |master: bool, joints: usize| -> Vec<(u32, Vec<String>)> {
            let m = messages(&three_joints(), master, &targets()[..joints], 1_000_000);
            assert!(m.iter().all(|m| m.log_time_ns == 20_000_000));
            m.iter().map(|m| (m.channel, fields(&c, m.channel, &m.payload))).collect()
        };
        let want = |w: Vec<(u32, Vec<&str>)>| -> Vec<(u32, Vec<String>)> {
            w.into_iter().map(|(id, f)| (id, f.into_iter().map(String::from).collect())).collect()
        };
        assert_eq!(got(false, 3), want(slave_fields()));
        assert_eq!(
            got(true, 3),
            want(vec![
                (1, vec!["x=1", "v=10", "force_sent=100"]),
                (2, vec!["x_r=0.5", "e=0.5"]),
                (3, vec!["age_in_s=0.005"]),
                (4, vec!["safe=1", "epoch=2"]),
                (9, vec!["x=2", "v=20", "force_sent=200"]),
                (10, vec!["x_r=1", "e=1"]),
                (13, vec!["x=3", "v=30", "force_sent=300"]),
                (14, vec!["x_r=1.5", "e=1.5"]),
            ])
        );
        // A run of one joint sends joint 1's alone, on channels 1 to 4 or 5 to 8.
        assert_eq!(got(false, 1), want(slave_fields()[..4].to_vec()));
    }

    /// The server advertises the channels of three joints, and a client subscribed to
    /// each gets every joint's values on them, each frame carrying its subscription id.
    #[test]
    fn a_client_of_three_joints_gets_every_joints_channel() {
        use tokio_tungstenite::tungstenite::{self, client::IntoClientRequest, Message};
        let c = channels(3);
        let server = ws::Server::start("127.0.0.1:0".parse().unwrap(), c.clone()).unwrap();
        let stream = std::net::TcpStream::connect(server.addr).unwrap();
        stream.set_read_timeout(Some(std::time::Duration::from_millis(50))).unwrap();
        let mut req = format!("ws://{}/", server.addr).into_client_request().unwrap();
        req.headers_mut().insert("sec-websocket-protocol", ws::SUBPROTOCOL.parse().unwrap());
        let (mut socket, _) = tungstenite::client(req, stream).unwrap();
        let mut json = || -> serde_json::Value {
            match socket.read().unwrap() {
                Message::Text(t) => serde_json::from_str(t.as_str()).unwrap(),
                other => panic!("expected a text message, got {other:?}"),
            }
        };
        assert_eq!(json()["op"], "serverInfo");
        let advertised = json();
        let topics: Vec<&str> =
            advertised["channels"].as_array().unwrap().iter().map(|c| c["topic"].as_str().unwrap()).collect();
        assert_eq!(topics, c.iter().map(|c| c.topic.as_str()).collect::<Vec<_>>());
        // Subscription id 100 + the channel's id, to every channel.
        let subs: Vec<serde_json::Value> =
            c.iter().map(|c| serde_json::json!({ "id": 100 + c.id, "channelId": c.id })).collect();
        socket
            .send(Message::text(serde_json::json!({ "op": "subscribe", "subscriptions": subs }).to_string()))
            .unwrap();
        // The subscription takes effect at some point after it is sent: publish until a
        // frame of every slave channel has come back.
        let mut got = std::collections::BTreeMap::new();
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        while got.len() < 8 {
            assert!(std::time::Instant::now() < deadline, "after 10 s only {got:?}");
            for m in messages(&three_joints(), false, &targets(), 1_000_000) {
                server.publisher().send(m.channel, m.log_time_ns, m.payload);
            }
            loop {
                let frame = match socket.read() {
                    Ok(Message::Binary(b)) => b,
                    Ok(_) => continue,
                    Err(tungstenite::Error::Io(e))
                        if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) =>
                    {
                        break
                    }
                    Err(e) => panic!("{e}"),
                };
                assert_eq!(frame[0], 1, "opcode of Message Data");
                let sub = u32::from_le_bytes(frame[1..5].try_into().unwrap());
                assert_eq!(u64::from_le_bytes(frame[5..13].try_into().unwrap()), 20_000_000);
                got.insert(sub - 100, fields(&c, sub - 100, &frame[13..]));
            }
        }
        let want: std::collections::BTreeMap<u32, Vec<String>> =
            slave_fields().into_iter().map(|(id, f)| (id, f.into_iter().map(String::from).collect())).collect();
        assert_eq!(got, want);
        let _ = socket.close(None);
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
        let live = channels(1);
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
