//! What a process of a run tells whoever looks (`teleop ls`): it is there, and how it is
//! doing. Each process declares a liveliness token `teleop/<run>/live/<role>/<scheme>`,
//! which Zenoh withdraws when the process ends or its session is lost, and answers
//! queries on `teleop/<run>/status/<role>` with a [`Status`] in JSON. The format is an
//! interface (docs/src/reference/wire.md, "Presence: liveliness and status").

use crate::clock::{Clock, LocalClock};
use crate::clocksync::ClockView;
use crate::keys::{chunk, Keys};
use anyhow::anyhow;
use common::wire::Start;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;
use zenoh::bytes::Encoding;
use zenoh::liveliness::LivelinessToken;
use zenoh::query::Queryable;
use zenoh::Wait;

/// The version of the [`Status`] format; a reader ignores a reply of another.
pub const STATUS_VERSION: u32 = 1;

/// The token's scheme chunk of a process that serves whichever scheme the run has (the
/// emulator, a device).
pub const ANY_SCHEME: &str = "any";

/// Where a process is in its run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Up, waiting for its peers or for the start.
    Waiting,
    /// The start is settled (it may lie a moment ahead); the loop steps.
    Running,
    /// The loop has ended; the process is writing its files and leaving.
    Ending,
}

/// A process's clock as it knows it: its offset from the master's clock (this clock
/// minus the master's), the error bound of that estimate, and the exchanges used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ClockStatus {
    pub offset_ns: i64,
    pub error_ns: i64,
    pub exchanges: u64,
}

/// The reply to a status query: one JSON object. Absent knowledge is `null`, never a
/// made-up value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    /// [`STATUS_VERSION`].
    pub version: u32,
    pub run: String,
    /// The token's role chunk.
    pub role: String,
    /// The token's scheme chunk.
    pub scheme: String,
    /// The process's Zenoh session id.
    pub zid: String,
    /// Its process id, on its host.
    pub pid: u32,
    /// When it declared itself, Unix time on its host's clock (ns).
    pub started_unix_ns: i64,
    /// How long ago that was, by its monotonic clock (ns).
    pub uptime_ns: i64,
    pub phase: Phase,
    /// The run's start on the master's clock (ns), once settled.
    pub run_start_unix_ns: Option<i64>,
    /// Now minus the run's start, both on the master's clock as this process estimates
    /// it (ns; negative before the start).
    pub run_time_ns: Option<i64>,
    /// The run's step (ns) and its last step, once settled.
    pub step_ns: Option<i64>,
    pub last_step: Option<i64>,
    /// A side's last step stepped (from 0 at the start), and whether any of its joints
    /// was in safe mode at it; `null` before its first step and for other processes.
    pub step: Option<i64>,
    pub safe: Option<bool>,
    /// `null` before the first clock exchange, and for a process outside the clock
    /// synchronisation (a device); the master's is offset 0, error 0.
    pub clock: Option<ClockStatus>,
    /// The roles this process expects in its run; `teleop ls` calls one without a token
    /// missing.
    pub peers: Vec<String>,
}

impl Status {
    /// Reads a status reply; `None` for anything but a JSON [`Status`] of this version.
    pub fn parse(bytes: &[u8]) -> Option<Status> {
        serde_json::from_slice::<Status>(bytes).ok().filter(|s| s.version == STATUS_VERSION)
    }
}

/// Who a process is in its run: its token's role and scheme chunks and the roles it
/// expects beside it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Identity {
    pub role: String,
    pub scheme: String,
    pub peers: Vec<String>,
}

impl Identity {
    /// A side (`master` or `slave`) running `scheme`: it expects the other side and,
    /// unless `direct`, the emulator.
    pub fn side(role: common::wire::Role, scheme: &str, direct: bool) -> Identity {
        let other = if role == common::wire::Role::Master { "slave" } else { "master" };
        let mut peers = vec![other.to_string()];
        if !direct {
            peers.push("emulator".into());
        }
        Identity { role: role.name().into(), scheme: scheme.into(), peers }
    }

    /// The channel emulator of a run: it expects both sides.
    pub fn emulator() -> Identity {
        Identity { role: "emulator".into(), scheme: ANY_SCHEME.into(), peers: vec!["master".into(), "slave".into()] }
    }

    /// A device process `role` (e.g. `slave-device`) beside `side`, which it expects.
    pub fn device(role: &str, side: &str) -> Identity {
        Identity { role: role.into(), scheme: ANY_SCHEME.into(), peers: vec![side.into()] }
    }
}

/// What the loop thread reports: its last step and safe mode, lock-free.
#[derive(Debug)]
pub struct Progress {
    /// The last step stepped, -1 before the first.
    step: AtomicI64,
    safe: AtomicBool,
}

impl Progress {
    /// Step `step` has been stepped, in safe mode or not.
    pub fn stepped(&self, step: i64, safe: bool) {
        self.safe.store(safe, Ordering::Relaxed);
        self.step.store(step, Ordering::Relaxed);
    }

    fn read(&self) -> (Option<i64>, Option<bool>) {
        let step = self.step.load(Ordering::Relaxed);
        (step >= 0).then(|| (step, self.safe.load(Ordering::Relaxed))).unzip()
    }
}

/// What a status reply is made of, shared with the queryable's callback.
#[derive(Debug)]
struct Shared<C = LocalClock> {
    run: String,
    identity: Identity,
    zid: String,
    started_unix_ns: i64,
    started: Instant,
    clock: Option<ClockView<C>>,
    settled: Mutex<(Phase, Option<Start>)>,
    progress: Arc<Progress>,
}

impl<C: Clock + Clone> Shared<C> {
    fn status(&self) -> Status {
        let (phase, start) = *self.settled.lock().unwrap_or_else(|e| e.into_inner());
        let (step, safe) = self.progress.read();
        let clock = self.clock.as_ref().and_then(|view| {
            let e = view.estimate()?;
            Some(ClockStatus { offset_ns: e.offset_ns, error_ns: e.err_ns, exchanges: view.exchanges() })
        });
        let run_time_ns = match (&self.clock, start) {
            (Some(view), Some(s)) => Some(view.reference_now_ns() - s.start_unix_ns),
            _ => None,
        };
        Status {
            version: STATUS_VERSION,
            run: self.run.clone(),
            role: self.identity.role.clone(),
            scheme: self.identity.scheme.clone(),
            zid: self.zid.clone(),
            pid: std::process::id(),
            started_unix_ns: self.started_unix_ns,
            uptime_ns: i64::try_from(self.started.elapsed().as_nanos()).unwrap_or(i64::MAX),
            phase,
            run_start_unix_ns: start.map(|s| s.start_unix_ns),
            run_time_ns,
            step_ns: start.map(|s| s.step_ns),
            last_step: start.map(|s| s.last_step),
            step,
            safe,
            clock,
            peers: self.identity.peers.clone(),
        }
    }
}

/// A process's presence in its run: the token and the status queryable, withdrawn when
/// dropped (or when the process dies: Zenoh withdraws a lost session's token).
#[derive(Debug)]
pub struct Presence {
    shared: Arc<Shared>,
    _status: Queryable<()>,
    _token: LivelinessToken,
}

impl Presence {
    /// Declares `identity` in run `keys`: first the status queryable, then the token, so
    /// that whoever sees the token can ask at once. `clock` is the process's view of the
    /// master's clock, if it takes part in the synchronisation.
    pub fn declare(
        session: &zenoh::Session,
        keys: &Keys,
        identity: Identity,
        clock: Option<ClockView>,
    ) -> anyhow::Result<Presence> {
        for word in [&identity.role, &identity.scheme] {
            if !chunk(word) {
                return Err(anyhow!("`{word}` cannot be a chunk of a liveliness token"));
            }
        }
        let (status_key, token_key) = (keys.status(&identity.role), keys.live_token(&identity.role, &identity.scheme));
        let shared = Arc::new(Shared {
            run: keys.run().to_string(),
            identity,
            zid: session.zid().to_string(),
            started_unix_ns: crate::clock::now_unix_ns(),
            started: Instant::now(),
            clock,
            settled: Mutex::new((Phase::Waiting, None)),
            progress: Arc::new(Progress { step: AtomicI64::new(-1), safe: AtomicBool::new(false) }),
        });
        let answer = (shared.clone(), status_key.clone());
        let status = session
            .declare_queryable(status_key.clone())
            .callback(move |query| {
                let (shared, key) = &answer;
                let json = serde_json::to_vec(&shared.status()).expect("a status serialises");
                if let Err(e) = query.reply(key.clone(), json).encoding(Encoding::APPLICATION_JSON).wait() {
                    tracing::debug!("a status reply on {key} failed: {e}");
                }
            })
            .wait()
            .map_err(|e| anyhow!("cannot declare the status queryable {status_key}: {e}"))?;
        let token = session
            .liveliness()
            .declare_token(token_key.clone())
            .wait()
            .map_err(|e| anyhow!("cannot declare the liveliness token {token_key}: {e}"))?;
        Ok(Presence { shared, _status: status, _token: token })
    }

    /// The run's start is settled.
    pub fn started(&self, start: &Start) {
        *self.shared.settled.lock().unwrap_or_else(|e| e.into_inner()) = (Phase::Running, Some(*start));
    }

    /// At work, with no start of its own to report (a device).
    pub fn running(&self) {
        self.shared.settled.lock().unwrap_or_else(|e| e.into_inner()).0 = Phase::Running;
    }

    /// The loop has ended.
    pub fn ending(&self) {
        self.shared.settled.lock().unwrap_or_else(|e| e.into_inner()).0 = Phase::Ending;
    }

    /// The loop's handle.
    pub fn progress(&self) -> Arc<Progress> {
        self.shared.progress.clone()
    }

    /// The status a query gets now.
    pub fn status(&self) -> Status {
        self.shared.status()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::ManualClock;
    use crate::clocksync::{ClientState, Exchange};
    use common::wire::Role;

    const MS: i64 = 1_000_000;

    fn shared<C: Clock + Clone>(identity: Identity, clock: Option<ClockView<C>>) -> Shared<C> {
        Shared {
            run: "r".into(),
            identity,
            zid: "1f".into(),
            started_unix_ns: 5,
            started: Instant::now(),
            clock,
            settled: Mutex::new((Phase::Waiting, None)),
            progress: Arc::new(Progress { step: AtomicI64::new(-1), safe: AtomicBool::new(false) }),
        }
    }

    #[test]
    fn a_status_says_null_for_what_is_not_known_yet_and_reads_back() {
        let s = shared::<LocalClock>(Identity::emulator(), None).status();
        assert_eq!((s.role.as_str(), s.scheme.as_str(), s.phase), ("emulator", "any", Phase::Waiting));
        assert_eq!((s.run_start_unix_ns, s.run_time_ns, s.step, s.safe, s.clock), (None, None, None, None, None));
        assert_eq!((s.run.as_str(), s.zid.as_str(), s.pid), ("r", "1f", std::process::id()));
        assert_eq!(s.peers, ["master", "slave"]);
        let json = serde_json::to_string(&s).unwrap();
        assert!(json.contains("\"phase\":\"waiting\"") && json.contains("\"clock\":null"), "{json}");
        assert_eq!(Status::parse(json.as_bytes()), Some(s.clone()));
        // Another version, or anything but a status, is not read.
        let other = json.replace("\"version\":1", "\"version\":2");
        assert_eq!(Status::parse(other.as_bytes()), None);
        assert_eq!(Status::parse(b"{}"), None);
        assert_eq!(Status::parse(b"\xff"), None);
        // A field a later version adds is ignored.
        let more = json.replacen('{', "{\"later\":[1,2],", 1);
        assert_eq!(Status::parse(more.as_bytes()), Some(s));
    }

    #[test]
    fn a_running_side_reports_its_step_safe_mode_run_time_and_clock_offset() {
        // This clock 250 ms ahead of the master's, 1 ms each way, the reply in just now:
        // offset 250 ms, error bound 1 ms (docs of `clocksync`).
        let clock = ManualClock::new(10_000 * MS);
        let state = Arc::new(Mutex::new(ClientState::default()));
        let e = Exchange { t1_ns: 9_998 * MS, t2_ns: 9_749 * MS, t3_ns: 9_749 * MS, t4_ns: 10_000 * MS };
        state.lock().unwrap().sent(0, e.t1_ns);
        assert!(state.lock().unwrap().reply(0, e.t1_ns, e.t2_ns, e.t3_ns, e.t4_ns));
        let slave = shared(Identity::side(Role::Slave, "wave", false), Some(ClockView::client(clock.clone(), state)));
        assert_eq!(slave.status().phase, Phase::Waiting);
        // The master started the run at 9000 ms on its clock: 750 ms ago by the estimate.
        let start = Start { run_id: 1, start_unix_ns: 9_000 * MS, step_ns: MS, last_step: 4000 };
        *slave.settled.lock().unwrap() = (Phase::Running, Some(start));
        slave.progress.stepped(749, true);
        let s = slave.status();
        assert_eq!(
            (s.role.as_str(), s.scheme.as_str(), s.peers.clone()),
            ("slave", "wave", vec!["master".to_string(), "emulator".to_string()])
        );
        assert_eq!((s.phase, s.step, s.safe), (Phase::Running, Some(749), Some(true)));
        assert_eq!((s.run_start_unix_ns, s.step_ns, s.last_step), (Some(9_000 * MS), Some(MS), Some(4000)));
        assert_eq!(s.run_time_ns, Some(750 * MS));
        assert_eq!(s.clock, Some(ClockStatus { offset_ns: 250 * MS, error_ns: MS + 1, exchanges: 1 }));
        clock.advance(10 * MS);
        slave.progress.stepped(759, false);
        let s = slave.status();
        assert_eq!((s.run_time_ns, s.step, s.safe), (Some(760 * MS), Some(759), Some(false)));
    }

    #[test]
    fn the_master_is_the_reference_and_a_direct_side_expects_no_emulator() {
        let clock = ManualClock::new(10_000 * MS);
        let master = shared(Identity::side(Role::Master, "proposed", true), Some(ClockView::reference(clock)));
        let start = Start { run_id: 1, start_unix_ns: 10_500 * MS, step_ns: MS, last_step: 6000 };
        master.settled.lock().unwrap().1 = Some(start);
        let s = master.status();
        assert_eq!(s.clock, Some(ClockStatus { offset_ns: 0, error_ns: 0, exchanges: 0 }));
        assert_eq!(s.run_time_ns, Some(-500 * MS), "half a second before the start");
        assert_eq!(s.peers, ["slave"]);
        assert_eq!(Identity::device("slave-device", "slave").peers, ["slave"]);
    }
}
