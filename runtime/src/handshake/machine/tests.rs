//! The handshake machine against itself and hand-made messages: lost and repeated
//! messages, a start in the past, a rejoin, a mismatch, the clock estimate.
use super::*;

const MS: i64 = 1_000_000;
const RUN: u64 = 7;
const LENGTH: (i64, i64) = (MS, 20_000);

fn hello(role: Role, param_hash: u64) -> Hello {
    let params = vec![("master.Mm".to_string(), if param_hash == 1 { "0.05" } else { "0.03" }.to_string())];
    Hello { run_id: RUN, role, param_hash, params, running: false }
}

fn at(ms: i64) -> Now {
    Now { ns: ms * MS, synchronised: true }
}

fn sent(actions: &[Action]) -> Vec<Message> {
    actions.iter().filter_map(|a| if let Action::Send(m) = a { Some(m.clone()) } else { None }).collect()
}

fn started(actions: &[Action]) -> Option<Start> {
    actions.iter().find_map(|a| if let Action::Started(s) = a { Some(*s) } else { None })
}

fn failure(actions: &[Action]) -> Option<String> {
    actions.iter().find_map(|a| if let Action::Failed(e) = a { Some(e.to_string()) } else { None })
}

type Outcome = (Option<Start>, Option<String>, i64);

/// Runs a master and a slave machine against each other on a time line of 1 ms
/// turns, each ticking at its own period; a message arrives in the turn after it
/// was sent, unless `lose(from_master, message)`. Returns each side's start or
/// failure, and the turn it came in.
fn exchange(master: Handshake, slave: Handshake, mut lose: impl FnMut(bool, &Message) -> bool) -> [Outcome; 2] {
    let mut machines = [master, slave];
    let mut out: [Outcome; 2] = Default::default();
    let mut inboxes: [Vec<Message>; 2] = Default::default();
    let mut next_tick = [0i64; 2];
    for t in 0..5_000 {
        let mut outgoing: [Vec<Message>; 2] = Default::default();
        for i in 0..2 {
            if out[i].0.is_some() || out[i].1.is_some() {
                continue;
            }
            let mut inputs: Vec<Input> = std::mem::take(&mut inboxes[i]).into_iter().map(Input::Message).collect();
            if t >= next_tick[i] {
                inputs.push(Input::Tick);
                next_tick[i] = t + machines[i].tick_period().as_millis() as i64;
            }
            for input in inputs {
                let period = machines[i].tick_period();
                let actions = machines[i].on(input, at(t));
                if machines[i].tick_period() != period {
                    next_tick[i] = t + machines[i].tick_period().as_millis() as i64;
                }
                outgoing[1 - i].extend(sent(&actions).into_iter().filter(|m| !lose(i == 0, m)));
                if let (None, None) = (&out[i].0, &out[i].1) {
                    out[i] = (started(&actions), failure(&actions), t);
                }
            }
        }
        for (inbox, new) in inboxes.iter_mut().zip(outgoing) {
            inbox.extend(new);
        }
        if out.iter().all(|o| o.0.is_some() || o.1.is_some()) {
            break;
        }
    }
    out
}

fn master() -> Handshake {
    Handshake::lead(hello(Role::Master, 1), LENGTH, true, false, Duration::from_secs(2), at(0))
}

fn slave() -> Handshake {
    Handshake::follow(hello(Role::Slave, 1), true, Some(Duration::from_secs(2)), at(0))
}

#[test]
fn both_start_on_the_masters_instant() {
    let [m, s] = exchange(master(), slave(), |_, _| false);
    let start = m.0.expect("the master starts");
    assert_eq!(s.0, Some(start), "the slave starts on the same instant");
    // The slave's Hello (sent at 0) arrives at 1 ms: start 1 s later, with the
    // master's length.
    assert_eq!(start, Start { run_id: RUN, start_unix_ns: 1_001 * MS, step_ns: MS, last_step: 20_000 });
    // The master starts on the Ack (at 3 ms); the slave at its first tick (every
    // 100 ms) less than 200 ms before the start, acknowledging until then.
    assert_eq!(m.2, 3);
    assert_eq!(s.2, 900);
}

#[test]
fn lost_hellos_are_repeated_until_one_gets_through() {
    // The first three messages each way are lost: the slave's Hellos of 0, 100 and
    // 200 ms, the master's of 0, 100 and 200 ms. The fourth pair gets through.
    let mut count = [0; 2];
    let [m, s] = exchange(master(), slave(), |from_master, _| {
        count[from_master as usize] += 1;
        count[from_master as usize] <= 3
    });
    let start = m.0.expect("the master starts");
    assert_eq!(start.start_unix_ns, 301 * MS + START_LEAD_NS);
    assert_eq!(s.0, Some(start));
    // Every Hello lost: the master gives up at its deadline, naming who is missing.
    let [m, s] = exchange(master(), slave(), |_, _| true);
    assert_eq!(m.1.as_deref(), Some("the slave did not answer within 2 s (heard no other process of the run)"));
    assert_eq!(s.1.as_deref(), Some("no master started the run within 2 s (heard no other process of the run)"));
    assert_eq!((m.2, s.2), (2_100, 2_100), "both give up at their first tick past the deadline");
}

#[test]
fn a_lost_ack_or_start_is_repeated_and_repeated_hellos_change_nothing() {
    // The master's first Start and the slave's first Ack are lost; the repeats (the
    // master's every 20 ms, the slave's Ack to each Start) get through.
    let (mut starts, mut acks) = (0, 0);
    let [m, s] = exchange(master(), slave(), |_, m| match m {
        Message::Start(_) => {
            starts += 1;
            starts == 1
        }
        Message::Ack(_) => {
            acks += 1;
            acks == 1
        }
        _ => false,
    });
    let start = m.0.expect("the master starts");
    assert_eq!(s.0, Some(start));
    assert_eq!(start.start_unix_ns, 1_001 * MS, "the instant fixed first, not a new one per repeat");
    // A slave that says Hello twice before the start: one start instant.
    let mut m = master();
    let first = m.on(Input::Message(Message::Hello(hello(Role::Slave, 1))), at(5));
    let again = m.on(Input::Message(Message::Hello(hello(Role::Slave, 1))), at(6));
    assert_eq!(sent(&first), vec![Message::Hello(hello(Role::Master, 1)), Message::Start(start_at(1_005))]);
    assert!(again.is_empty(), "{again:?}");
    assert_eq!(
        sent(&m.on(Input::Tick, at(25))),
        vec![Message::Hello(hello(Role::Master, 1)), Message::Start(start_at(1_005))]
    );
    // An Ack of another instant or another run is not ours.
    let ack = |run_id, start_ms: i64| Message::Ack(Ack { run_id, role: Role::Slave, start_unix_ns: start_ms * MS });
    assert!(m.on(Input::Message(ack(RUN, 1_004)), at(30)).is_empty());
    assert!(m.on(Input::Message(ack(RUN + 1, 1_005)), at(31)).is_empty());
    assert_eq!(started(&m.on(Input::Message(ack(RUN, 1_005)), at(32))), Some(start_at(1_005)));
}

fn start_at(ms: i64) -> Start {
    Start { run_id: RUN, start_unix_ns: ms * MS, step_ns: MS, last_step: 20_000 }
}

#[test]
fn unacknowledged_start_instants_time_out_before_the_start() {
    let mut m = Handshake::lead(hello(Role::Master, 1), LENGTH, true, true, Duration::from_secs(2), at(0));
    m.on(Input::Message(Message::Hello(hello(Role::Slave, 1))), at(1));
    assert!(m
        .on(Input::Message(Message::Hello(hello(Role::Emulator, 0))), at(2))
        .iter()
        .any(|a| matches!(a, Action::Send(Message::Start(_)))));
    let ack = Message::Ack(Ack { run_id: RUN, role: Role::Slave, start_unix_ns: 1_002 * MS });
    assert!(m.on(Input::Message(ack), at(3)).is_empty(), "the emulator has not acknowledged yet");
    assert!(failure(&m.on(Input::Tick, at(802))).is_none(), "200 ms before the start: still in time");
    assert_eq!(
        failure(&m.on(Input::Tick, at(803))).as_deref(),
        Some("the peers did not acknowledge the start instant in time")
    );
    assert!(m.on(Input::Tick, at(804)).is_empty(), "a failed handshake says nothing more");
}

#[test]
fn a_start_instant_in_the_past_starts_at_once_and_is_a_rejoin() {
    // A restarted slave hears a running master's Hello and its Start of a run that
    // began 5 s ago: it acknowledges and starts at once.
    let mut s = Handshake::follow(hello(Role::Slave, 1), true, Some(Duration::from_secs(2)), at(9_999));
    let mut running_master = hello(Role::Master, 1);
    running_master.running = true;
    assert!(s.on(Input::Message(Message::Hello(running_master)), at(10_000)).is_empty());
    let actions = s.on(Input::Message(Message::Start(start_at(5_000))), at(10_001));
    let ack = Message::Ack(Ack { run_id: RUN, role: Role::Slave, start_unix_ns: 5_000 * MS });
    assert_eq!(sent(&actions), vec![ack]);
    let start = started(&actions).expect("starts at once");
    assert!(start.start_unix_ns < 10_001 * MS, "the caller knows it rejoins");
}

#[test]
fn a_running_side_lets_a_restarted_peer_rejoin() {
    let start = start_at(5_000);
    let mut running_slave = Handshake::running(hello(Role::Slave, 1), start);
    let mut own_hello = hello(Role::Slave, 1);
    own_hello.running = true;
    // A restarted master rejoins through the running slave: it adopts the run's
    // start instead of fixing its own.
    let [m, s] = exchange(master(), running_slave.clone(), |_, _| false);
    assert_eq!(m.0, Some(start));
    assert_eq!((s.0, s.1), (None, None), "the running side goes on");
    // Its Hello out at 0 ms, the answer in at 2 ms: the running slave's Hello first,
    // which does not end the handshake (a running slave's Start follows), then its Start.
    assert_eq!(m.2, 2);
    // What it said: our Hello marked running (never answered in turn), and the Start.
    let restarted = Message::Hello(hello(Role::Master, 1));
    assert_eq!(
        sent(&running_slave.on(Input::Message(restarted), at(9_000))),
        vec![Message::Hello(own_hello.clone()), Message::Start(start)]
    );
    // Another running process, our own role, another run: no answer.
    let mut running_master = hello(Role::Master, 1);
    running_master.running = true;
    let mut other_run = hello(Role::Master, 1);
    other_run.run_id = RUN + 1;
    for h in [running_master, hello(Role::Slave, 1), other_run] {
        assert!(running_slave.on(Input::Message(Message::Hello(h)), at(9_001)).is_empty());
    }
    // A peer with other parameters hears who we are (so that it can name the
    // mismatch) but not the start; the emulator checks nothing and gets it.
    let mismatched = Message::Hello(hello(Role::Master, 2));
    assert_eq!(sent(&running_slave.on(Input::Message(mismatched), at(9_002))), vec![Message::Hello(own_hello.clone())]);
    let emulator = Message::Hello(hello(Role::Emulator, 0));
    assert_eq!(
        sent(&running_slave.on(Input::Message(emulator), at(9_003))),
        vec![Message::Hello(own_hello), Message::Start(start)]
    );
    assert_eq!(running_slave.answered(), 3);
}

#[test]
fn a_parameter_mismatch_is_named_on_both_sides() {
    let other = Handshake::follow(hello(Role::Slave, 2), true, Some(Duration::from_secs(2)), at(0));
    let [m, s] = exchange(master(), other, |_, _| false);
    assert_eq!(m.1.as_deref(), Some("parameter mismatch with the slave: master.Mm (ours 0.05, theirs 0.03)"));
    assert_eq!(s.1.as_deref(), Some("parameter mismatch with the master: master.Mm (ours 0.03, theirs 0.05)"));
    // The emulator does not check, and a Hello of another run is nobody's business.
    let mut e = Handshake::follow(hello(Role::Emulator, 0), false, None, at(0));
    assert!(e.on(Input::Message(Message::Hello(hello(Role::Master, 2))), at(1)).is_empty());
    let mut m = master();
    let mut other_run = hello(Role::Slave, 2);
    other_run.run_id = RUN + 1;
    assert!(m.on(Input::Message(Message::Hello(other_run)), at(1)).is_empty());
}

#[test]
fn a_follower_waits_for_a_clock_estimate_and_a_master_that_keeps_its_instant() {
    let mut s = slave();
    s.on(Input::Message(Message::Hello(hello(Role::Master, 1))), at(1));
    // No offset estimate yet: the start cannot be put on this clock; no Ack.
    let unsynchronised = Now { ns: 2 * MS, synchronised: false };
    assert!(s.on(Input::Message(Message::Start(start_at(1_000))), unsynchronised).is_empty());
    let late = Now { ns: 2_001 * MS, synchronised: false };
    assert_eq!(
        failure(&s.on(Input::Tick, late)).as_deref(),
        Some("the master answered no clock request within 2 s (heard the master)")
    );
    // A Start before the master's Hello (lost) is not taken either.
    let mut s = slave();
    assert!(s.on(Input::Message(Message::Start(start_at(1_000))), at(1)).is_empty());
    s.on(Input::Message(Message::Hello(hello(Role::Master, 1))), at(2));
    assert_eq!(sent(&s.on(Input::Message(Message::Start(start_at(1_000))), at(3))).len(), 1, "the Ack");
    // The same instant again is acknowledged again; another one is an error of its own.
    assert_eq!(sent(&s.on(Input::Message(Message::Start(start_at(1_000))), at(23))).len(), 1);
    let changed = s.on(Input::Message(Message::Start(start_at(1_200))), at(43));
    assert_eq!(
        failure(&changed).as_deref(),
        Some("the master changed the start instant (from 1000000000 to 1200000000 ns on its clock): a restarted master, or two on one run")
    );
    assert!(matches!(changed.last(), Some(Action::Failed(HandshakeError::StartChanged { .. }))));
}

#[test]
fn a_timeout_names_who_was_heard() {
    // A master that heard the emulator (twice) and a process of another run, never
    // the slave; a slave that heard only the emulator.
    let mut m = Handshake::lead(hello(Role::Master, 1), LENGTH, true, true, Duration::from_secs(1), at(0));
    let emulator = Message::Hello(hello(Role::Emulator, 0));
    let stranger = Message::Hello(Hello { run_id: RUN + 1, ..hello(Role::Slave, 1) });
    for (t, msg) in [(10, &emulator), (20, &stranger), (30, &emulator)] {
        assert!(failure(&m.on(Input::Message(msg.clone()), at(t))).is_none());
    }
    let failed = failure(&m.on(Input::Tick, at(1_001)));
    assert_eq!(failed.as_deref(), Some("the slave did not answer within 1 s (heard the channel emulator)"));
    let mut s = Handshake::follow(hello(Role::Slave, 1), true, Some(Duration::from_secs(1)), at(0));
    s.on(Input::Message(emulator), at(5));
    let failed = failure(&s.on(Input::Tick, at(1_001)));
    assert_eq!(failed.as_deref(), Some("no master started the run within 1 s (heard the channel emulator)"));
}
