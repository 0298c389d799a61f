//! A side's meta.json: the account of its run, from what the loop, the recorders and
//! the clock synchronisation report at its end.

use super::plant::PlantLink;
use super::stepper::{Health, LoopCounts};
use super::{Counters, Meta, SideConfig, Started};
use crate::meta::Recording;
use std::sync::atomic::Ordering;

/// What the loop did, for meta.json.
pub(super) struct Outcome {
    /// The first step run and the one after the last.
    pub(super) first: i64,
    pub(super) end: i64,
    pub(super) counts: LoopCounts,
    pub(super) health: Health,
    /// The wall-clock steps applied during the run, in seconds.
    pub(super) wall_steps_s: Vec<f64>,
    /// The loop ran with the real-time settings in force.
    pub(super) rt: bool,
    pub(super) hellos_answered: u64,
}

/// The side's meta.json: its identity, what it received and dropped, how the loop kept
/// time, the recording and the clock synchronisation at the end.
pub(super) fn account(
    side: &SideConfig<'_>,
    started: &Started,
    outcome: Outcome,
    counters: &Counters,
    recording: Recording,
    est_end: Option<crate::clocksync::Estimate>,
    plant: Option<&PlantLink>,
) -> Meta {
    let (start, step_ns, steps) = (started.start.start_unix_ns, started.start.step_ns, started.start.last_step);
    let Outcome { first, end, counts, health, wall_steps_s, rt, hellos_answered } = outcome;
    let clock = &started.clock;
    let plant_kind = side.scenario.plant(side.role).kind;
    Meta {
        role: side.role.name().into(),
        scheme: side.scheme.name().into(),
        run: side.args.run.clone(),
        run_id: side.id,
        start_unix_ns: start,
        step_ns,
        steps_planned: steps + 1,
        steps_run: end - first,
        completed: end == steps + 1,
        rt,
        received: counters.received.load(Ordering::Relaxed),
        dropped_undecodable: counters.undecodable.load(Ordering::Relaxed),
        dropped_other_run: counters.other_run.load(Ordering::Relaxed),
        dropped_wrong_kind: counters.wrong_kind.load(Ordering::Relaxed),
        authenticated: side.auth.is_on(),
        dropped_unauthenticated: counters.unauthenticated.load(Ordering::Relaxed),
        ignored_unauthenticated: side.auth.refused(),
        dropped_implausible: counts.implausible,
        dropped_jump: counts.jump,
        dropped_bad_stamp: counts.bad_stamp,
        dropped_stale: counts.stale,
        peer_faults: counts.peer_faults,
        safe_entries: counts.safe_entries,
        safe_steps: counts.safe_steps,
        realignments: counts.realignments,
        epoch: counts.epoch,
        rejoined_at_s: started.rejoining.then_some(first as f64 * step_ns as f64 * 1e-9),
        hellos_answered,
        overruns: counts.overruns,
        lateness_p50_s: health.lateness.quantile_s(0.5),
        lateness_p99_s: health.lateness.quantile_s(0.99),
        lateness_max_s: health.lateness.max_s(),
        safe_mode: health.safe,
        length_from: started.length_from.into(),
        trace_every: side.args.trace_every,
        recording,
        wall_clock_steps_s: wall_steps_s,
        wall_minus_monotonic_s: crate::clock::wall_minus_monotonic_ns() as f64 * 1e-9,
        cpu_s: crate::cpu_seconds(),
        wall_s: (clock.reference_now_ns() - start).max(0) as f64 * 1e-9,
        clock_offset_s: est_end.map_or(f64::NAN, |e| e.offset_ns as f64 * 1e-9),
        clock_offset_err_s: est_end.map_or(f64::NAN, |e| e.err_ns as f64 * 1e-9),
        clock_exchanges: clock.exchanges(),
        plant: plant.map(|p| p.meta(plant_kind.name(), &counts)),
        failure: None,
    }
}
