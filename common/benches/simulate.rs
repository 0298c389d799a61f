//! Criterion benchmarks of the core: one 20 s nominal simulation (both schemes and the
//! target), with the target loop alone as the in-run baseline; one step of both nodes
//! and the channel; each node's step of one joint and of seven (the paper's joint seven
//! times, the one-joint step the baseline); a history lookup; the emulator's delay line;
//! the codec; a delay-profile evaluation and arrival releases, cold and in a channel's
//! order.

use common::channel::DelayLine;
use common::history::History;
use common::sample::{JointSample, PerJoint};
use common::scenario::Scenario;
use common::scheme::Scheme;
use common::sim::{simulate, simulate_target, Simulator};
use common::wire::{decode, encode, Message};
use common::Sample;
use criterion::{black_box, criterion_group, criterion_main, Criterion};

/// The whole simulation, and one grid step of both nodes and the channel.
fn simulation(c: &mut Criterion) {
    let s = Scenario::paper();
    c.bench_function("sim/nominal_20s_all_schemes", |b| b.iter(|| simulate(black_box(&s), &Scheme::all())));
    c.bench_function("sim/target_only_20s", |b| b.iter(|| simulate_target(black_box(&s), 0)));

    // One grid step of both nodes and the channel, inside a real run (restarted at the
    // end of the scenario so the states stay on the paper's trajectory); under the
    // proposed scheme once more with the paper's joint seven times a side.
    let seven = Scenario::from_toml("joints = 7\n", "bench", std::path::Path::new("."), "seven").expect("valid");
    let runs = Scheme::all().into_iter().map(|scheme| (scheme, &s, String::new()));
    for (scheme, s, tag) in runs.chain([(Scheme::PROPOSED, &seven, "_7_joints".to_string())]) {
        let mut sim = Simulator::new(s, scheme);
        let mut k = 0;
        c.bench_function(&format!("step/master_slave_channel_{}{tag}", scheme.name()), |b| {
            b.iter(|| {
                if k > s.steps() {
                    sim = Simulator::new(s, scheme);
                    k = 0;
                }
                k += 1;
                black_box(sim.step())
            })
        });
    }
}

/// A sample of `joints` joints, each at `(x, v, force)`, stamped `stamp_ns`.
fn sample(joints: usize, stamp_ns: i64, (x, v, force): (f64, f64, f64)) -> Sample {
    let joint = JointSample { x, v, force, words: [0.0; 6] };
    Sample {
        run_id: 0,
        seq: 9600,
        stamp_ns,
        delay_in_ns: 400_000_000,
        sync: Default::default(),
        joints: PerJoint::from_elem(joint, joints),
    }
}

/// Each node's step alone, from a state in the middle of the nominal run, with the
/// sample that arrived at that step, for one joint (`node/`) and for the paper's joint
/// seven times (`node7/`). A fresh clone per iteration (set up untimed, in cache,
/// dropped untimed) keeps the state on the trajectory.
fn nodes(c: &mut Criterion) {
    for joints in [1usize, 7] {
        let s = match joints {
            1 => Scenario::paper(),
            n => Scenario::from_toml(&format!("joints = {n}\n"), "bench", std::path::Path::new("."), "joints")
                .expect("a valid scenario"),
        };
        node_steps(c, &s, if joints == 1 { "node" } else { "node7" });
    }
}

fn node_steps(c: &mut Criterion, s: &Scenario, group: &str) {
    let joints = s.joint_count();
    let mut sim = Simulator::new(s, Scheme::PROPOSED);
    for _ in 0..10_000 {
        sim.step();
    }
    let t_ns = 10_000 * s.step_ns;
    let (master, slave) = (sim.master().boxed_clone(), sim.slave().boxed_clone());
    let to_master = [sample(joints, t_ns - 400_000_000, (0.1, 0.2, 0.05))];
    let to_slave = [sample(joints, t_ns - 400_000_000, (0.5, 0.3, 1.0))];
    c.bench_function(&format!("{group}/master_step"), |b| {
        b.iter_batched(
            || master.clone(),
            |mut m| {
                let out = m.step(t_ns, &to_master);
                (m, black_box(out)) // the node is dropped outside the timing
            },
            criterion::BatchSize::PerIteration,
        )
    });
    c.bench_function(&format!("{group}/slave_step"), |b| {
        b.iter_batched(
            || slave.clone(),
            |mut n| {
                let out = n.step(t_ns, &to_slave);
                (n, black_box(out))
            },
            criterion::BatchSize::PerIteration,
        )
    });
}

/// The parts of a step: a history lookup, the emulator's delay line, the codec, a delay
/// profile and arrival releases.
fn parts(c: &mut Criterion) {
    let s = Scenario::paper();
    let mut h = History::<5>::new([0.0; 5], 2_000_000_000);
    for i in 0..1000 {
        h.push(i * 1_000_000, [i as f64; 5]);
    }
    let mut probe = 0i64;
    c.bench_function("history/lookup_1000", |b| {
        b.iter(|| {
            probe = (probe + 377_777) % 999_000_000;
            black_box(h.at(black_box(probe)))
        })
    });

    // The emulator's delay line: schedule one sample and release one, at steady state
    // (about 400 samples in flight, as with the paper's 0.4 s delay at 1 kHz).
    let mut line = DelayLine::new(s.delay_m2s.clone(), false);
    let mut stamp = 0i64;
    for _ in 0..400 {
        line.push(stamp, [0u8; common::wire::sample_bytes(1)]);
        stamp += 1_000_000;
    }
    c.bench_function("channel/delay_line_push_pop", |b| {
        b.iter(|| {
            line.push(stamp, [0u8; common::wire::sample_bytes(1)]);
            stamp += 1_000_000;
            black_box(line.pop_due(i64::MAX))
        })
    });

    // The codec: one sample each way.
    let sample = Message::Master(sample(1, 3, (0.1, 0.2, 0.3)));
    let bytes = encode(&sample);
    c.bench_function("wire/encode_sample", |b| b.iter(|| black_box(encode(black_box(&sample)))));
    c.bench_function("wire/decode_sample", |b| b.iter(|| black_box(decode(black_box(&bytes)))));

    let channel = s.delay_m2s.clone();
    c.bench_function("delay/sine_profile", |b| b.iter(|| black_box(channel.profile.delay_ns(black_box(123_456_789)))));
    c.bench_function("delay/arrival_release", |b| b.iter(|| black_box(channel.release_ns(black_box(123_456_789)))));
    // A channel's releases: stamps 1 ms apart, each solve started from the last roots.
    let mut warm = common::delay::Warm::default();
    let mut stamp = 0i64;
    c.bench_function("delay/arrival_release_warm", |b| {
        b.iter(|| {
            stamp = (stamp + 1_000_000) % 20_000_000_000;
            black_box(channel.release_ns_warm(black_box(stamp), &mut warm))
        })
    });
}

criterion_group!(benches, simulation, nodes, parts);
criterion_main!(benches);
