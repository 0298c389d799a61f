//! A side node with an external plant, driven by hand (sans IO): it takes the device's
//! measured state, carries its position forward by the velocity over its age, reports
//! the age, commands the saturated control, and on a device fault (no state, or one
//! older than the timeout) goes safe, the master commanding no force and the slave
//! holding with damping. A simulated plant ignores measured states.

use common::node::Node;
use common::plant::{DeviceJoint, PlantKind, PlantSetup, PlantState, SimulatedDevice};
use common::role::Role;
use common::scenario::Scenario;
use common::scheme::Scheme;
use common::signal::Signal;
use common::sim::{simulate_target, VirtualChannel};
use std::path::Path;

const MS: i64 = 1_000_000;

fn external(role: Role, limit: f64) -> Box<dyn Node> {
    let s = Scenario::paper();
    let mut setup = s.side_setup(Scheme::PROPOSED);
    let plant =
        PlantSetup { kind: PlantKind::External, state_timeout_ns: 10 * MS, command_limit_n: limit, lead_ns: MS };
    if role == Role::Master {
        setup.master_plant = plant;
    } else {
        setup.slave_plant = plant;
    }
    Scheme::PROPOSED.node(role, setup, None)
}

#[test]
fn the_master_uses_the_measured_state_and_commands_no_force_on_a_device_fault() {
    let mut node = external(Role::Master, 0.5);
    node.step(0, &[]);
    let t = node.telemetry()[0];
    assert!(t.device_fault && t.safe && t.u == 0.0 && t.device_age_ns.is_none(), "no state yet: {t:?}");

    node.set_plant_state(PlantState::at(0, 0.2, 1.0, 0.3));
    node.set_plant_state(PlantState::at(-MS, 9.0, 9.0, 9.0)); // older: ignored
    let sample = node.step(MS, &[]);
    let t = node.telemetry()[0];
    assert_eq!(t.device_age_ns, Some(MS));
    assert!(!t.device_fault);
    assert_eq!((t.x, t.v, t.force), (0.2 + 1.0 * 1e-3, 1.0, 0.3), "carried forward by v age");
    assert_eq!((sample.first().x, sample.first().v), (t.x, t.v));
    assert!(t.u.abs() <= 0.5, "saturated: {}", t.u);
    // Unsaturated, the same step commands more than the limit: the saturation acted.
    let mut free = external(Role::Master, 100.0);
    free.step(0, &[]);
    free.set_plant_state(PlantState::at(0, 0.2, 1.0, 0.3));
    free.step(MS, &[]);
    assert!(free.telemetry()[0].u.abs() > 0.5, "{}", free.telemetry()[0].u);
    assert_eq!(t.u, free.telemetry()[0].u.clamp(-0.5, 0.5));

    // 11 ms after the last state: a device fault, no force.
    node.step(11 * MS, &[]);
    let t = node.telemetry()[0];
    assert!(t.device_fault && t.safe && t.u == 0.0, "{t:?}");
    assert_eq!(t.device_age_ns, Some(11 * MS));
}

#[test]
fn the_slave_holds_with_damping_on_a_device_fault() {
    let mut node = external(Role::Slave, 100.0);
    node.set_plant_state(PlantState::at(0, 0.3, 0.5, 0.2));
    node.step(0, &[]);
    assert!(!node.telemetry()[0].safe, "fresh state, link within its bound");
    node.step(20 * MS, &[]);
    let t = node.telemetry()[0];
    assert!(t.device_fault && t.safe);
    let p = Scenario::paper().models().params;
    // It holds where it was when safe mode began (the latest state carried forward by
    // its velocity, no further than the 10 ms timeout), from that state:
    // -Bs vs - Ks (xs - hold), no environment term.
    assert_eq!(t.x, 0.3 + 0.5 * 0.01);
    assert_eq!(t.u, -p.bs * 0.5 - p.ks * (t.x - t.x));
    assert_ne!(t.u, t.force - p.bs * 0.5, "the environment term is left out");
}

#[test]
fn a_simulated_plant_ignores_measured_states() {
    let s = Scenario::paper();
    let mut a = Scheme::PROPOSED.node(Role::Master, s.side_setup(Scheme::PROPOSED), None);
    let mut b = a.clone();
    b.set_plant_state(PlantState::at(0, 5.0, 5.0, 5.0));
    for k in 0..5 {
        assert_eq!(a.step(k * MS, &[]), b.step(k * MS, &[]));
    }
    assert!(a.telemetry()[0].device_age_ns.is_none() && !a.telemetry()[0].device_fault);
}

/// Both nodes with external plants, each a [`SimulatedDevice`] stepped every `device_ns`
/// (its state published at its step, the latest command held over it), over a delay-free
/// transport of `transport_ns` each way, on paper-nominal's channel: the rms errors from
/// the target, (exm, exs). As `teleop device` and the sides do it, without the network.
fn co_simulated(lead_s: f64, device_ns: i64, transport_ns: i64) -> (f64, f64) {
    let s = Scenario::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper-nominal.toml")).unwrap();
    let mut setup = s.side_setup(Scheme::PROPOSED);
    let plant = PlantSetup {
        kind: PlantKind::External,
        state_timeout_ns: 200 * MS,
        command_limit_n: 100.0,
        lead_ns: (lead_s * 1e9) as i64,
    };
    (setup.master_plant, setup.slave_plant) = (plant, plant);
    let mut nodes = [
        Scheme::PROPOSED.node(Role::Master, setup.clone(), None),
        Scheme::PROPOSED.node(Role::Slave, setup.clone(), None),
    ];
    let j = setup.first();
    let master = DeviceJoint {
        models: &j.models,
        environment: j.environment,
        x0: j.xm0,
        v0: j.vm0,
        force: j.operator_force.clone(),
        disturbance: Signal::Zero,
    };
    let slave = DeviceJoint {
        models: &j.models,
        environment: j.environment,
        x0: j.xs0,
        v0: j.vs0,
        force: Signal::Zero,
        disturbance: Signal::Zero,
    };
    let mut devices =
        [SimulatedDevice::new(Role::Master, &[master], None), SimulatedDevice::new(Role::Slave, &[slave], None)];
    let mut channels = [VirtualChannel::new(s.delay_m2s.clone()), VirtualChannel::new(s.delay_s2m.clone())];
    // In flight: (arrival, state) to each node, (arrival, command) to each device.
    let mut states: [Vec<(i64, PlantState)>; 2] = Default::default();
    let mut commands: [Vec<(i64, f64)>; 2] = Default::default();
    let mut held = [0.0; 2];
    // The devices publish at rest before the run starts, as `teleop device` does.
    let mut t_dev = -20 * MS;
    let (mut arrived, mut sq) = (Vec::new(), [0.0; 2]);
    let target = simulate_target(&s, 0);
    for (k, tp) in target.iter().enumerate() {
        let t = k as i64 * MS;
        while t_dev <= t {
            for d in 0..2 {
                let measured = devices[d].measure(t_dev.max(0) as f64 * 1e-9);
                states[d].push((t_dev + transport_ns, PlantState::of(t_dev, measured)));
                if let Some(&(_, c)) = commands[d].iter().rev().find(|(at, _)| *at <= t_dev) {
                    held[d] = c;
                }
                commands[d].retain(|(at, _)| *at > t_dev);
                if t_dev >= 0 {
                    devices[d].advance(t_dev as f64 * 1e-9, device_ns as f64 * 1e-9, &[held[d]]);
                }
            }
            t_dev += device_ns;
        }
        for d in 0..2 {
            for (_, st) in states[d].iter().filter(|(at, _)| *at <= t) {
                nodes[d].set_plant_state(st.clone());
            }
            states[d].retain(|(at, _)| *at > t);
        }
        let mut sent = Vec::new();
        for d in 0..2 {
            // The master hears s2m (channel 1), the slave m2s (channel 0).
            channels[1 - d].deliver(t, &mut arrived);
            sent.push(nodes[d].step(t, &arrived));
            commands[d].push((t + transport_ns, nodes[d].telemetry()[0].u));
        }
        for (d, sample) in sent.into_iter().enumerate() {
            channels[d].send(sample.stamp_ns, sample);
        }
        sq[0] += (nodes[0].telemetry()[0].x - tp.xm).powi(2);
        sq[1] += (nodes[1].telemetry()[0].x - tp.xs).powi(2);
    }
    let n = target.len() as f64;
    ((sq[0] / n).sqrt(), (sq[1] / n).sqrt())
}

/// The sampled-data loop through a device costs tracking: the command computed from a
/// state measured `age` ago is held over a step and reaches the device `transport` later,
/// where the in-process node evaluates every force at every RK4 stage. The master cancels
/// the operator's force (`-alpha Fh`), so it feels it most. Predicting the measured force
/// by its rate over the age plus the plant's lead (`lead_s`: the command's way to the
/// device, its transport and on average half the device's period, plus half a step)
/// brings both sides within 5 % of the in-process run, with devices at 2 kHz and 0.3 ms
/// or 1 ms each way, and closer than with no lead.
#[test]
fn external_plants_co_simulated_with_their_devices_track_the_in_process_run() {
    let s = Scenario::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper-nominal.toml")).unwrap();
    let e = *common::sim::simulate(&s, &[Scheme::PROPOSED]).runs[0].errors();
    for transport_ns in [300_000, MS] {
        let lead_s = (transport_ns + 250_000 + 500_000) as f64 * 1e-9;
        let (m, sl) = co_simulated(lead_s, 500_000, transport_ns);
        let (m0, _) = co_simulated(0.0, 500_000, transport_ns);
        let (rm, rs, rm0) = (m / e.rms_exm, sl / e.rms_exs, m0 / e.rms_exm);
        eprintln!("transport {transport_ns} ns: rms exm / in-process {rm:.4} (lead 0: {rm0:.4}), exs {rs:.4}");
        assert!((0.95..=1.05).contains(&rm) && (0.95..=1.05).contains(&rs), "{rm} {rs}");
        assert!(rm < rm0, "the lead helps: {rm} against {rm0}");
    }
}
