//! `teleop ls`: the runs that are live on the Zenoh network it joins. It asks Zenoh for
//! the liveliness tokens under `teleop/*/live/**` (every process of a run holds one,
//! `runtime::presence`, withdrawn when the process ends or its session is lost), then
//! queries `teleop/*/status/*` for each process's status, and joins the two: a run, its
//! processes with their state, run time, step, safe mode and clock offset, and the
//! roles its processes expect that hold no token ("missing"). `--watch` looks again
//! every few seconds and says what appeared and what went. [`join`], [`changes`] and
//! [`table`] are the pure parts; [`look`] is the one that talks to Zenoh.

use crate::Failure;
use anyhow::anyhow;
use runtime::keys::{parse_status_key, Keys, LiveToken};
use runtime::net::ZenohArgs;
use runtime::presence::{Status, ANY_SCHEME};
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};
use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use zenoh::query::{ConsolidationMode, QueryTarget};

#[derive(Debug, clap::Args)]
pub struct LsArgs {
    /// Only this run (default: every run).
    #[arg(long)]
    pub run: Option<String>,
    /// Print JSON instead of the table (with --watch, one document per line).
    #[arg(long)]
    pub json: bool,
    /// Keep watching: look again every SECONDS (default 1) and print each process that
    /// appeared or went, until Ctrl-C.
    #[arg(long, value_name = "SECONDS", num_args = 0..=1, default_missing_value = "1")]
    pub watch: Option<f64>,
    /// Seconds to wait for the tokens, then for the status replies.
    #[arg(long, default_value_t = 2.0)]
    pub timeout: f64,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// The version of `teleop ls --json`'s document.
pub const LISTING_VERSION: u32 = 1;

/// One process of a run: its token's role and scheme and, if it answered, its status.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProcessView {
    pub role: String,
    pub scheme: String,
    pub status: Option<Status>,
}

/// One live run: every process that holds a token, and the roles they expect that do not.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunView {
    pub run: String,
    /// The schemes of its tokens other than `any`, comma-separated (`null`: none).
    pub scheme: Option<String>,
    /// The master's run time, else the longest any process reports (ns).
    pub run_time_ns: Option<i64>,
    pub processes: Vec<ProcessView>,
    pub missing: Vec<String>,
}

/// A process that appeared or went between two looks.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Change {
    pub run: String,
    pub role: String,
    pub scheme: String,
    pub change: ChangeKind,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ChangeKind {
    Appeared,
    Gone,
}

/// What `teleop ls --json` prints: one look, with `--watch` what changed since the last.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Listing {
    pub version: u32,
    /// When the look began, Unix time on this host (ns).
    pub t_unix_ns: i64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub changes: Option<Vec<Change>>,
    pub runs: Vec<RunView>,
}

/// The order roles are listed in: the run's three processes, then the rest by name.
fn role_rank(role: &str) -> (usize, &str) {
    (["master", "slave", "emulator"].iter().position(|r| *r == role).unwrap_or(3), role)
}

/// Joins the tokens seen with the status replies: a run per run name, a process per
/// token (one per status reply of its run, role and scheme when several processes answer
/// for it; a token that no status of its scheme answers, such as one declared by
/// another process in the role's name, has none), the statuses without a token left out.
pub fn join(tokens: impl IntoIterator<Item = LiveToken>, statuses: Vec<Status>) -> Vec<RunView> {
    let mut runs: BTreeMap<String, BTreeSet<(String, String)>> = BTreeMap::new();
    for t in tokens {
        runs.entry(t.run).or_default().insert((t.role, t.scheme));
    }
    runs.into_iter()
        .map(|(run, tokens)| {
            let mut processes = Vec::new();
            for (role, scheme) in &tokens {
                let mut answered: Vec<&Status> =
                    statuses.iter().filter(|s| s.run == run && s.role == *role && s.scheme == *scheme).collect();
                answered.sort_by(|a, b| a.zid.cmp(&b.zid));
                answered.dedup_by(|a, b| a.zid == b.zid);
                let status =
                    |s: Option<&Status>| ProcessView { role: role.clone(), scheme: scheme.clone(), status: s.cloned() };
                match answered.as_slice() {
                    [] => processes.push(status(None)),
                    many => processes.extend(many.iter().map(|s| status(Some(s)))),
                }
            }
            processes.sort_by(|a, b| role_rank(&a.role).cmp(&role_rank(&b.role)));
            let present: BTreeSet<&str> = tokens.iter().map(|(role, _)| role.as_str()).collect();
            let mut missing: Vec<String> = processes
                .iter()
                .flat_map(|p| p.status.iter().flat_map(|s| s.peers.iter()))
                .filter(|peer| !present.contains(peer.as_str()))
                .cloned()
                .collect::<BTreeSet<_>>()
                .into_iter()
                .collect();
            missing.sort_by(|a, b| role_rank(a).cmp(&role_rank(b)));
            let schemes: BTreeSet<&str> =
                tokens.iter().map(|(_, scheme)| scheme.as_str()).filter(|s| *s != ANY_SCHEME).collect();
            let scheme = (!schemes.is_empty()).then(|| schemes.into_iter().collect::<Vec<_>>().join(","));
            let times = |master: bool| {
                processes
                    .iter()
                    .filter(|p| (p.role == "master") == master)
                    .filter_map(|p| p.status.as_ref()?.run_time_ns)
                    .max()
            };
            let run_time_ns = times(true).or_else(|| times(false));
            RunView { run, scheme, run_time_ns, processes, missing }
        })
        .collect()
}

/// The processes that appeared and went from `before` to `after`, by run, role and scheme.
pub fn changes(before: &[RunView], after: &[RunView]) -> Vec<Change> {
    let ids = |runs: &[RunView]| -> BTreeSet<(String, (usize, String), String)> {
        runs.iter()
            .flat_map(|r| {
                r.processes.iter().map(|p| {
                    let (rank, role) = role_rank(&p.role);
                    (r.run.clone(), (rank, role.to_string()), p.scheme.clone())
                })
            })
            .collect()
    };
    let (was, is) = (ids(before), ids(after));
    let change = |(run, (_, role), scheme): &(String, (usize, String), String), change| Change {
        run: run.clone(),
        role: role.clone(),
        scheme: scheme.clone(),
        change,
    };
    let gone = was.difference(&is).map(|id| change(id, ChangeKind::Gone));
    let appeared = is.difference(&was).map(|id| change(id, ChangeKind::Appeared));
    gone.chain(appeared).collect()
}

/// Seconds with two decimals; `starts in` before the start; `-` unknown.
fn run_time(ns: Option<i64>) -> String {
    match ns {
        None => "-".into(),
        Some(t) if t < 0 => format!("starts in {:.2} s", -t as f64 * 1e-9),
        Some(t) => format!("{:.2} s", t as f64 * 1e-9),
    }
}

/// A process's row: its state, run time, step, safe mode and clock offset.
fn cells(run: &RunView, p: &ProcessView) -> Vec<String> {
    let head = [run.run.clone(), p.role.clone(), p.scheme.clone()];
    let Some(s) = &p.status else {
        return head.into_iter().chain(["?", "-", "-", "-", "-"].map(String::from)).collect();
    };
    let phase = serde_json::to_value(s.phase).ok().and_then(|v| v.as_str().map(String::from)).unwrap_or_default();
    let step = match (s.step, s.last_step) {
        (Some(k), Some(n)) => format!("{k}/{n}"),
        (Some(k), None) => k.to_string(),
        _ => "-".into(),
    };
    let safe = s.safe.map_or("-", |safe| if safe { "yes" } else { "no" }).to_string();
    let clock = match &s.clock {
        None => "-".into(),
        Some(c) if p.role == "master" && c.offset_ns == 0 && c.error_ns == 0 => "reference".into(),
        Some(c) => format!("{:+.3} ms ± {:.3} ms", c.offset_ns as f64 * 1e-6, c.error_ns as f64 * 1e-6),
    };
    head.into_iter().chain([phase, run_time(s.run_time_ns), step, safe, clock]).collect()
}

/// The readable listing: one row per process and per missing role, columns aligned.
pub fn table(runs: &[RunView]) -> String {
    if runs.is_empty() {
        return "no live runs\n".into();
    }
    let mut rows =
        vec![["RUN", "ROLE", "SCHEME", "STATE", "RUN TIME", "STEP", "SAFE", "CLOCK OFFSET"].map(String::from).to_vec()];
    for run in runs {
        rows.extend(run.processes.iter().map(|p| cells(run, p)));
        for role in &run.missing {
            let row = [run.run.as_str(), role, "-", "missing", "-", "-", "-", "-"];
            rows.push(row.map(String::from).to_vec());
        }
    }
    let widths: Vec<usize> =
        (0..rows[0].len()).map(|c| rows.iter().map(|r| r[c].chars().count()).max().unwrap_or(0)).collect();
    let mut out = String::new();
    for row in rows {
        let line: Vec<String> = row.iter().zip(&widths).map(|(cell, w)| format!("{cell:<w$}")).collect();
        out += line.join("  ").trim_end();
        out.push('\n');
    }
    out
}

/// A change as a line of the readable watch: the time of day (UTC), the run, the role,
/// the scheme and what happened.
pub fn change_line(t_unix_ns: i64, c: &Change) -> String {
    let day_s = t_unix_ns.div_euclid(1_000_000_000).rem_euclid(86_400);
    let what = match c.change {
        ChangeKind::Appeared => "appeared",
        ChangeKind::Gone => "gone",
    };
    let (h, m, s) = (day_s / 3600, day_s / 60 % 60, day_s % 60);
    format!("{h:02}:{m:02}:{s:02} UTC  {}  {} ({})  {what}", c.run, c.role, c.scheme)
}

/// One look at the network: the tokens under `keys`' live key, then the statuses of
/// its status keys, each wait at most `timeout`.
pub async fn look(session: &zenoh::Session, keys: &Keys, timeout: Duration) -> anyhow::Result<Vec<RunView>> {
    let replies = session
        .liveliness()
        .get(keys.live_tokens())
        .timeout(timeout)
        .await
        .map_err(|e| anyhow!("cannot ask for the liveliness tokens: {e}"))?;
    let mut tokens = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        match reply.result().map(|s| LiveToken::parse(s.key_expr().as_str())) {
            Ok(Some(token)) => tokens.push(token),
            Ok(None) => tracing::debug!("a token of a foreign shape, ignored"),
            Err(e) => tracing::debug!("a liveliness reply with an error: {e:?}"),
        }
    }
    let mut statuses = Vec::new();
    if !tokens.is_empty() {
        let replies = session
            .get(keys.statuses())
            .target(QueryTarget::All)
            .consolidation(ConsolidationMode::None)
            .timeout(timeout)
            .await
            .map_err(|e| anyhow!("cannot query the statuses: {e}"))?;
        while let Ok(reply) = replies.recv_async().await {
            let Ok(sample) = reply.result() else { continue };
            let key = parse_status_key(sample.key_expr().as_str());
            match Status::parse(&sample.payload().to_bytes()) {
                Some(s) if key.as_ref() == Some(&(s.run.clone(), s.role.clone())) => statuses.push(s),
                _ => tracing::debug!("a status reply on {} that is not a status, ignored", sample.key_expr()),
            }
        }
    }
    Ok(join(tokens, statuses))
}

/// A number of seconds a flag takes: finite, more than 0 and at most `most`.
fn seconds(flag: &str, value: f64, most: f64) -> Result<Duration, Failure> {
    if value.is_finite() && value > 0.0 && value <= most {
        Ok(Duration::from_secs_f64(value))
    } else {
        Err(Failure::Input(anyhow!("{flag}: a number of seconds, more than 0 and at most {most}, got {value}")))
    }
}

pub fn run(args: &LsArgs) -> Result<(), Failure> {
    let keys = Keys::pattern(args.run.as_deref().unwrap_or("*")).map_err(Failure::Input)?;
    let timeout = seconds("--timeout", args.timeout, 60.0)?;
    let every = args.watch.map(|w| seconds("--watch", w, 3600.0)).transpose()?;
    let config = args.zenoh.config().map_err(Failure::Input)?;
    runtime::program::block_on(|stop| async move {
        let session = zenoh::open(config).await.map_err(|e| {
            Failure::Run(anyhow!("cannot open the Zenoh session: {}", e.to_string().replace('\n', "; ")))
        })?;
        let result = match every {
            None => once(&session, &keys, timeout, args.json).await,
            Some(every) => watch(&session, &keys, (timeout, every), args.json, &stop).await,
        };
        let _ = session.close().await;
        result.map_err(Failure::Run)
    })
}

/// Prints `text` on stdout at once.
fn emit(text: &str) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes()).and_then(|()| out.flush()).map_err(|e| anyhow!("cannot write to stdout: {e}"))
}

fn json_line(listing: &Listing) -> anyhow::Result<String> {
    Ok(serde_json::to_string(listing)? + "\n")
}

/// One look, printed.
async fn once(session: &zenoh::Session, keys: &Keys, timeout: Duration, json: bool) -> anyhow::Result<()> {
    let t_unix_ns = runtime::clock::now_unix_ns();
    let runs = look(session, keys, timeout).await?;
    emit(&if json {
        json_line(&Listing { version: LISTING_VERSION, t_unix_ns, changes: None, runs })?
    } else {
        table(&runs)
    })
}

/// A look every `every` until `stop`: the first printed whole, then each that changed
/// something, with its changes.
async fn watch(
    session: &zenoh::Session,
    keys: &Keys,
    (timeout, every): (Duration, Duration),
    json: bool,
    stop: &AtomicBool,
) -> anyhow::Result<()> {
    let mut before: Option<Vec<RunView>> = None;
    while !stop.load(Ordering::Relaxed) {
        let t_unix_ns = runtime::clock::now_unix_ns();
        let began = tokio::time::Instant::now();
        let runs = look(session, keys, timeout).await?;
        let changed = before.as_ref().map(|b| changes(b, &runs));
        if changed.as_ref().is_none_or(|c| !c.is_empty()) {
            let text = if json {
                json_line(&Listing {
                    version: LISTING_VERSION,
                    t_unix_ns,
                    changes: changed.clone(),
                    runs: runs.clone(),
                })?
            } else {
                let lines: String = changed.iter().flatten().map(|c| change_line(t_unix_ns, c) + "\n").collect();
                format!("{lines}{}\n", table(&runs))
            };
            emit(&text)?;
        }
        before = Some(runs);
        let next = began + every;
        while !stop.load(Ordering::Relaxed) && tokio::time::Instant::now() < next {
            let left = next.saturating_duration_since(tokio::time::Instant::now());
            tokio::time::sleep(left.min(Duration::from_millis(50))).await;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests;
