//! A side node with an external plant, driven by hand (sans IO): it takes the device's
//! measured state, carries its position forward by the velocity over its age, reports
//! the age, commands the saturated control, and on a device fault (no state, or one
//! older than the timeout) goes safe, the master commanding no force and the slave
//! holding with damping. A simulated plant ignores measured states.

use common::node::Node;
use common::plant::{PlantKind, PlantSetup, PlantState};
use common::scenario::Scenario;
use common::scheme::Scheme;

const MS: i64 = 1_000_000;

fn external(master: bool, limit: f64) -> Box<dyn Node> {
    let s = Scenario::paper();
    let mut setup = s.side_setup(Scheme::PROPOSED);
    let plant = PlantSetup { kind: PlantKind::External, state_timeout_ns: 10 * MS, command_limit_n: limit };
    if master {
        setup.master_plant = plant;
    } else {
        setup.slave_plant = plant;
    }
    Scheme::PROPOSED.node(master, setup, None)
}

#[test]
fn the_master_uses_the_measured_state_and_commands_no_force_on_a_device_fault() {
    let mut node = external(true, 0.5);
    node.step(0, &[]);
    let t = *node.telemetry();
    assert!(t.device_fault && t.safe && t.u == 0.0 && t.device_age_ns.is_none(), "no state yet: {t:?}");

    node.set_plant_state(PlantState { stamp_ns: 0, x: 0.2, v: 1.0, force: 0.3 });
    node.set_plant_state(PlantState { stamp_ns: -MS, x: 9.0, v: 9.0, force: 9.0 }); // older: ignored
    let sample = node.step(MS, &[]);
    let t = *node.telemetry();
    assert_eq!(t.device_age_ns, Some(MS));
    assert!(!t.device_fault);
    assert_eq!((t.x, t.v, t.force), (0.2 + 1.0 * 1e-3, 1.0, 0.3), "carried forward by v age");
    assert_eq!((sample.x, sample.v), (t.x, t.v));
    assert!(t.u.abs() <= 0.5, "saturated: {}", t.u);
    // Unsaturated, the same step commands more than the limit: the saturation acted.
    let mut free = external(true, 100.0);
    free.step(0, &[]);
    free.set_plant_state(PlantState { stamp_ns: 0, x: 0.2, v: 1.0, force: 0.3 });
    free.step(MS, &[]);
    assert!(free.telemetry().u.abs() > 0.5, "{}", free.telemetry().u);
    assert_eq!(t.u, free.telemetry().u.clamp(-0.5, 0.5));

    // 11 ms after the last state: a device fault, no force.
    node.step(11 * MS, &[]);
    let t = *node.telemetry();
    assert!(t.device_fault && t.safe && t.u == 0.0, "{t:?}");
    assert_eq!(t.device_age_ns, Some(11 * MS));
}

#[test]
fn the_slave_holds_with_damping_on_a_device_fault() {
    let mut node = external(false, 100.0);
    node.set_plant_state(PlantState { stamp_ns: 0, x: 0.3, v: 0.5, force: 0.2 });
    node.step(0, &[]);
    assert!(!node.telemetry().safe, "fresh state, link within its bound");
    node.step(20 * MS, &[]);
    let t = *node.telemetry();
    assert!(t.device_fault && t.safe);
    let p = Scenario::paper().models.params;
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
    let mut a = Scheme::PROPOSED.node(true, s.side_setup(Scheme::PROPOSED), None);
    let mut b = a.clone();
    b.set_plant_state(PlantState { stamp_ns: 0, x: 5.0, v: 5.0, force: 5.0 });
    for k in 0..5 {
        assert_eq!(a.step(k * MS, &[]), b.step(k * MS, &[]));
    }
    assert!(a.telemetry().device_age_ns.is_none() && !a.telemetry().device_fault);
}
