//! 7. Recording: the side's MCAP writer with its chunks uncompressed, lz4 and zstd, (a)
//!    its cost per step in this process (a second of a side's rows written as its writer
//!    thread writes them, a chunk closed every 200 steps), medians and the ratios to
//!    uncompressed, with the bytes a step takes; (b) loop lateness of master and slave at
//!    1 kHz uncompressed and with zstd (the default), in alternating runs of the same
//!    bench, medians and ratios, with the bytes an hour the slave's trace.mcap grows by
//!    (docs/src/guide/long-sessions.md).

use super::{lateness_ratios, median_time, stats, BenchArgs, Report};
use crate::run::run_scheme;
use crate::Failure;
use anyhow::anyhow;
use common::gate::Verdict;
use common::output::{InboxRow, Record, SideRow};
use common::scheme::Scheme;
use runtime::mcap::{Compression, McapFile};
use runtime::record::args::RecordArgs;
use std::path::Path;

/// A second of a side's rows at 1 kHz: a trace row and an inbox row a step, with values
/// that move as a trajectory does.
fn a_second() -> Vec<(SideRow, InboxRow)> {
    (0..1000i64)
        .filter_map(|k| {
            let t = (k * 1_000_000) as f64 * 1e-9;
            let (x, v) = ((3.0 * t).sin() * 0.4, (3.0 * t).cos() * 1.2);
            let row = SideRow {
                t_s: t,
                x,
                v,
                force: -0.3 * x,
                u: 0.1 * v,
                xmhat: x + 1e-4,
                vmhat: v - 1e-4,
                xshat: x * 0.99,
                vshat: v * 0.99,
                lateness_s: 1e-5 * (k % 7) as f64,
                compute_s: 2e-6,
                device_age_s: f64::NAN,
                ..SideRow::default()
            };
            let inbox =
                InboxRow::of_force(k, k * 1_000_000 - 20_000, k as u64, &[-0.3 * x], Verdict::Accepted).next()?;
            Some((row, inbox))
        })
        .collect()
}

/// `none`, `lz4` or `zstd`.
fn name(compression: Compression) -> &'static str {
    match compression {
        Compression::None => "none",
        other => other.name(),
    }
}

/// Writes `rows` with `compression` as a side's writer does (a chunk closed every 200
/// steps); the file's bytes.
fn write(rows: &[(SideRow, InboxRow)], compression: Compression) -> anyhow::Result<u64> {
    let mut f = McapFile::new(std::io::Cursor::new(Vec::with_capacity(1 << 20)))?.compressed(compression);
    for (k, (row, inbox)) in rows.iter().enumerate() {
        f.write("/slave", inbox)?;
        f.write("/slave", row)?;
        if k % 200 == 199 {
            f.flush()?;
        }
    }
    Ok(f.finish()?.into_inner().len() as u64)
}

pub(super) fn measure(report: &mut Report, args: &BenchArgs, zero: &Path) -> Result<(), Failure> {
    let us = |x: f64| x * 1e6;
    report.say("7. recording: the side's trace.mcap uncompressed, lz4 and zstd".into());
    let rows = a_second();
    let mut writer = serde_json::Map::new();
    let kinds = [Compression::None, Compression::Lz4, Compression::Zstd];
    let mut cost = [0.0; 3];
    for (i, compression) in kinds.into_iter().enumerate() {
        let bytes = write(&rows, compression)?;
        let t = median_time(21, || {
            let _ = write(&rows, compression);
        });
        cost[i] = t / rows.len() as f64;
        let name = name(compression);
        report.say(format!(
            "  writer, {name:<4}: {:>6.2} us a step (median of 21 seconds of rows), {:>6.0} bytes a step",
            us(cost[i]),
            bytes as f64 / rows.len() as f64
        ));
        writer.insert(
            name.into(),
            serde_json::json!({ "s_per_step": cost[i], "bytes_per_step": bytes as f64 / rows.len() as f64 }),
        );
    }
    report.say(format!("  writer cost, lz4 / none: {:.2}, zstd / none: {:.2}", cost[1] / cost[0], cost[2] / cost[0]));
    let mut scenario = crate::load_scenario(zero)?;
    scenario.set_timing(args.seconds, 0.001).map_err(|e| Failure::Input(anyhow!(e.problem)))?;
    report.say(format!("  loop lateness at 1 kHz ({} s each, alternating; microseconds)", args.seconds));
    report.say(format!(
        "  {:<22} {:>10} {:>10} {:>10} {:>10} {:>14}",
        "run", "master p50", "master p99", "slave p50", "slave p99", "slave MB/h"
    ));
    let mut runs = Vec::new();
    for (k, compression) in
        [Compression::None, Compression::Zstd, Compression::None, Compression::Zstd].into_iter().enumerate()
    {
        let zstd = compression == Compression::Zstd;
        let what = if zstd { "zstd" } else { "uncompressed" };
        tracing::info!("7 recording: run {} of 4 ({what})", k + 1);
        let dir = args.out.join(format!("recording-{k}"));
        let record = RecordArgs { mcap_compression: compression, ..RecordArgs::default() };
        let opts = crate::launch::Options { record, ..Default::default() };
        run_scheme(zero, &scenario, Scheme::PROPOSED, &dir, &opts)?;
        let side = |s: &str| -> anyhow::Result<[f64; 3]> {
            let rows = SideRow::read(&std::fs::read_to_string(dir.join(s).join("trace.csv"))?)?;
            Ok(stats(rows.iter().map(|r| r.lateness_s).collect()))
        };
        let (m, s) = (side("master")?, side("slave")?);
        let mcap = std::fs::metadata(dir.join("slave").join("trace.mcap")).map_or(f64::NAN, |m| m.len() as f64);
        let per_hour = mcap / args.seconds * 3600.0 / 1e6;
        report.say(format!(
            "  {what:<22} {:>10.1} {:>10.1} {:>10.1} {:>10.1} {per_hour:>14.0}",
            us(m[0]),
            us(m[1]),
            us(s[0]),
            us(s[1])
        ));
        runs.push(
            serde_json::json!({ "zstd": zstd, "master_lateness_s": m, "slave_lateness_s": s, "slave_mcap_bytes": mcap }),
        );
    }
    let ratios = lateness_ratios(report, &runs, "zstd", ("uncompressed", "zstd"));
    report.insert("recording", serde_json::json!({ "writer": writer, "runs": runs, "medians": ratios }));
    Ok(())
}
