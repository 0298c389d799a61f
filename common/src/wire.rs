//! The wire format: every message is one version byte followed by the bincode encoding
//! (fixed-width integers, little endian) of a [`Message`]. One [`encode`] and one
//! [`decode`]; `decode` rejects another version, trailing bytes, truncation and any
//! non-finite number, so that a bad datagram is counted and dropped, never used. A
//! side's sample on the wire is the [`Sample`] the nodes exchange.

use crate::plant::PlantState;
use crate::sample::{PerJoint, Sample, MAX_JOINTS};
use serde::{Deserialize, Serialize};

/// The version byte every message starts with.
/// 3: [`Start`] carries the run's step and last step (the planned end); 4: a sample
/// carries every joint, each with its words; 5: so do a plant's state and command and
/// an operator's force.
pub const WIRE_VERSION: u8 = 5;

/// The size of an encoded sample of `joints` joints: 63 bytes and 72 a joint.
pub const fn sample_bytes(joints: usize) -> usize {
    63 + 72 * joints
}

/// Larger datagrams are refused before decoding.
pub const MAX_MESSAGE_BYTES: usize = 64 * 1024;

pub use crate::role::Role;

/// Announces a process and the parameters its predictors depend on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Hello {
    pub run_id: u64,
    pub role: Role,
    pub param_hash: u64,
    /// `(field, value)` of every hashed parameter, so that a mismatch can be named.
    pub params: Vec<(String, String)>,
    /// Sent by a process whose run is going (answering one that joins): never answered,
    /// so that two running processes do not echo each other.
    pub running: bool,
}

/// The master fixes the common start instant (ns on its clock, about Unix time) and
/// the run's planned end for everyone: steps `0..=last_step` of `step_ns` each, so the
/// last step is at `start_unix_ns + last_step * step_ns`. The master is the one source
/// of truth for the run's length; the emulator and a rejoining side follow it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Start {
    pub run_id: u64,
    pub start_unix_ns: i64,
    pub step_ns: i64,
    pub last_step: i64,
}

impl Start {
    /// The instant of the last step, on the master's clock.
    pub fn end_unix_ns(&self) -> i64 {
        self.start_unix_ns.saturating_add(self.last_step.saturating_mul(self.step_ns))
    }

    /// The run's planned length, s.
    pub fn duration_s(&self) -> f64 {
        self.last_step.saturating_mul(self.step_ns) as f64 / 1e9
    }
}

/// A process confirms it will start at `start_unix_ns`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Ack {
    pub run_id: u64,
    pub role: Role,
    pub start_unix_ns: i64,
}

/// The operator's external force from an outside program (haptic device, joystick):
/// one force (N·m) per joint, in joint order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Force {
    pub seq: u64,
    pub force_n: PerJoint<f64>,
}

/// A side's command to its external plant on `teleop/<run>/<side>/plant/command`:
/// `step` is the step number (from 0 at the run's start), `stamp_ns` the step's
/// instant as Unix time (ns) on the side's host clock, `t_ns` its run time
/// (`step * step_ns`), `force_n` every joint's force (N·m) in joint order, already
/// saturated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantCommand {
    pub run_id: u64,
    pub step: u64,
    pub stamp_ns: i64,
    pub t_ns: i64,
    pub force_n: PerJoint<f64>,
}

/// A clock client (slave, emulator) asks the master for its time: `t1_ns` is the
/// client's clock when it sent the request (NTP's origin timestamp).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ClockRequest {
    pub run_id: u64,
    pub role: Role,
    pub seq: u64,
    pub t1_ns: i64,
}

/// The master's answer: the request's `t1_ns` echoed, and its own clock when the request
/// came in (`t2_ns`) and when the answer left (`t3_ns`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ClockReply {
    pub run_id: u64,
    pub role: Role,
    pub seq: u64,
    pub t1_ns: i64,
    pub t2_ns: i64,
    pub t3_ns: i64,
}

/// Every message of the protocol.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Message {
    Master(Sample),
    Slave(Sample),
    Hello(Hello),
    Start(Start),
    Ack(Ack),
    Force(Force),
    /// A process is done (end of run or shutdown).
    Bye {
        run_id: u64,
        role: Role,
    },
    /// Clock synchronisation (`runtime::clocksync`), on keys of their own.
    ClockRequest(ClockRequest),
    ClockReply(ClockReply),
    /// An external plant's device and its side ([`crate::plant`]).
    PlantState(PlantState),
    PlantCommand(PlantCommand),
}

/// Why bytes were not a message.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum WireError {
    #[error("empty message")]
    Empty,
    #[error("message of {0} bytes is over the {MAX_MESSAGE_BYTES}-byte limit")]
    Oversized(usize),
    #[error("wire version {0}, expected {WIRE_VERSION}")]
    Version(u8),
    #[error("undecodable: {0}")]
    Malformed(String),
    #[error("{0} trailing bytes")]
    Trailing(usize),
    #[error("non-finite number in field `{0}`")]
    NonFinite(&'static str),
    #[error("a message of {0} joints (1 to {MAX_JOINTS} are possible)")]
    Joints(usize),
}

fn config() -> impl bincode::config::Config {
    bincode::config::standard().with_fixed_int_encoding().with_little_endian().with_limit::<MAX_MESSAGE_BYTES>()
}

/// The bytes of `m`.
pub fn encode(m: &Message) -> Vec<u8> {
    let mut out = vec![WIRE_VERSION];
    bincode::serde::encode_into_std_write(m, &mut out, config()).expect("encoding into a Vec cannot fail");
    out
}

/// The message in `bytes`, checked: see the module doc.
pub fn decode(bytes: &[u8]) -> Result<Message, WireError> {
    let (&version, body) = bytes.split_first().ok_or(WireError::Empty)?;
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(WireError::Oversized(bytes.len()));
    }
    if version != WIRE_VERSION {
        return Err(WireError::Version(version));
    }
    let (m, used): (Message, usize) =
        bincode::serde::decode_from_slice(body, config()).map_err(|e| WireError::Malformed(e.to_string()))?;
    if used != body.len() {
        return Err(WireError::Trailing(body.len() - used));
    }
    check_finite(&m)?;
    Ok(m)
}

fn check_finite(m: &Message) -> Result<(), WireError> {
    let finite = |name, v: f64| if v.is_finite() { Ok(()) } else { Err(WireError::NonFinite(name)) };
    let joints = |n: usize| if (1..=MAX_JOINTS).contains(&n) { Ok(()) } else { Err(WireError::Joints(n)) };
    match m {
        Message::Master(s) | Message::Slave(s) => {
            joints(s.joints.len())?;
            s.joints.iter().try_for_each(|j| {
                finite("x", j.x)?;
                finite("v", j.v)?;
                finite("force", j.force)?;
                j.words.iter().try_for_each(|&z| finite("words", z))
            })
        }
        Message::Force(f) => {
            joints(f.force_n.len())?;
            f.force_n.iter().try_for_each(|&z| finite("force_n", z))
        }
        Message::PlantState(p) => {
            joints(p.joints.len())?;
            p.joints.iter().try_for_each(|j| {
                finite("x", j.x)?;
                finite("v", j.v)?;
                finite("force_n", j.force_n)
            })
        }
        Message::PlantCommand(c) => {
            joints(c.force_n.len())?;
            c.force_n.iter().try_for_each(|&z| finite("force_n", z))
        }
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::align::SyncInfo;
    use crate::plant::JointMeasurement;
    use crate::sample::{JointSample, PerJoint};
    use proptest::prelude::*;

    /// A sample of `n` joints: joint `j` at `(0.5 + j, -1 - j, 2 + j)` with words `0.25 + j`.
    fn joints(n: usize) -> Sample {
        let sync = SyncInfo { epoch: 2, safe: true, confirmed: false, proposal: 3, resume_ns: 9_000_000 };
        let j = |j: usize| {
            let j = j as f64;
            JointSample { x: 0.5 + j, v: -1.0 - j, force: 2.0 + j, words: [0.25 + j; 6] }
        };
        Sample { run_id: 7, seq: 3, stamp_ns: 1_000_000, delay_in_ns: -1, sync, joints: (0..n).map(j).collect() }
    }

    fn sample() -> Sample {
        joints(1)
    }

    #[test]
    fn golden_bytes_of_master_samples_of_one_three_and_seven_joints() {
        for n in [1usize, 3, 7] {
            let bytes = encode(&Message::Master(joints(n)));
            let mut want = vec![WIRE_VERSION, 0, 0, 0, 0]; // version, variant 0 as u32
            want.extend(7u64.to_le_bytes());
            want.extend(3u64.to_le_bytes());
            want.extend(1_000_000i64.to_le_bytes());
            want.extend((-1i64).to_le_bytes());
            want.extend(2u32.to_le_bytes()); // sync: epoch, safe, confirmed, proposal, resume
            want.push(1);
            want.push(0);
            want.extend(3u32.to_le_bytes());
            want.extend(9_000_000i64.to_le_bytes());
            want.extend((n as u64).to_le_bytes()); // the joint count
            for j in 0..n {
                let j = j as f64;
                want.extend((0.5 + j).to_le_bytes());
                want.extend((-1.0 - j).to_le_bytes());
                want.extend((2.0 + j).to_le_bytes());
                for _ in 0..6 {
                    want.extend((0.25 + j).to_le_bytes());
                }
            }
            assert_eq!(bytes, want, "{n} joints");
            assert_eq!(bytes.len(), sample_bytes(n), "samples of {n} joints are fixed-size");
            assert_eq!(decode(&bytes), Ok(Message::Master(joints(n))));
        }
    }

    #[test]
    fn a_sample_of_no_joint_or_of_more_than_sixteen_is_refused() {
        for n in [0usize, 17] {
            assert_eq!(decode(&encode(&Message::Slave(joints(n)))), Err(WireError::Joints(n)));
        }
        assert!(decode(&encode(&Message::Slave(joints(16)))).is_ok());
    }

    #[test]
    fn golden_bytes_of_an_operator_force() {
        // The payload a device driver publishes on teleop/<run>/operator/force (docs/src/reference/wire.md).
        let bytes = encode(&Message::Force(Force { seq: 2, force_n: [1.5].into_iter().collect() }));
        let mut want = vec![WIRE_VERSION, 5, 0, 0, 0];
        want.extend(2u64.to_le_bytes());
        want.extend(1u64.to_le_bytes()); // the joint count
        want.extend(1.5f64.to_le_bytes());
        assert_eq!(bytes, want);
    }

    #[test]
    fn golden_bytes_of_a_start() {
        // The master's start instant and planned end (docs/src/reference/wire.md).
        let start = Start { run_id: 7, start_unix_ns: 1_000, step_ns: 1_000_000, last_step: 60_000 };
        let bytes = encode(&Message::Start(start));
        let mut want = vec![WIRE_VERSION, 3, 0, 0, 0]; // version 3, variant 3 (Start) as u32
        want.extend(7u64.to_le_bytes());
        want.extend(1_000i64.to_le_bytes());
        want.extend(1_000_000i64.to_le_bytes());
        want.extend(60_000i64.to_le_bytes());
        assert_eq!(bytes, want);
        assert_eq!(bytes.len(), 37);
        assert_eq!(start.end_unix_ns(), 1_000 + 60_000_000_000);
        assert_eq!(start.duration_s(), 60.0);
    }

    #[test]
    fn golden_bytes_of_a_clock_exchange() {
        let bytes = encode(&Message::ClockRequest(ClockRequest { run_id: 7, role: Role::Slave, seq: 2, t1_ns: -5 }));
        let mut want = vec![WIRE_VERSION, 7, 0, 0, 0];
        want.extend(7u64.to_le_bytes());
        want.extend(1u32.to_le_bytes()); // Role::Slave
        want.extend(2u64.to_le_bytes());
        want.extend((-5i64).to_le_bytes());
        assert_eq!(bytes, want);
        let reply = ClockReply { run_id: 7, role: Role::Emulator, seq: 2, t1_ns: 1, t2_ns: 2, t3_ns: 3 };
        let bytes = encode(&Message::ClockReply(reply));
        assert_eq!(&bytes[..5], &[WIRE_VERSION, 8, 0, 0, 0]);
        assert_eq!(bytes.len(), 5 + 8 + 4 + 8 * 4);
    }

    /// `n` measured joints: joint `j` at `(0.5 + j, -1 - j, 2 + j)`.
    fn measured(n: usize) -> PerJoint<JointMeasurement> {
        (0..n).map(|j| j as f64).map(|j| JointMeasurement { x: 0.5 + j, v: -1.0 - j, force_n: 2.0 + j }).collect()
    }

    #[test]
    fn golden_bytes_of_plant_states_and_commands_of_one_and_three_joints() {
        // What a device driver publishes and receives (docs/src/reference/wire.md).
        for n in [1usize, 3] {
            let state = PlantState { run_id: 7, seq: 2, stamp_ns: -3, joints: measured(n) };
            let mut want = vec![WIRE_VERSION, 9, 0, 0, 0]; // version, variant 9 as u32
            want.extend(7u64.to_le_bytes());
            want.extend(2u64.to_le_bytes());
            want.extend((-3i64).to_le_bytes());
            want.extend((n as u64).to_le_bytes());
            for j in 0..n {
                let j = j as f64;
                want.extend((0.5 + j).to_le_bytes());
                want.extend((-1.0 - j).to_le_bytes());
                want.extend((2.0 + j).to_le_bytes());
            }
            assert_eq!(encode(&Message::PlantState(state.clone())), want, "{n} joints");
            assert_eq!(want.len(), 37 + 24 * n);
            let forces: PerJoint<f64> = (0..n).map(|j| -1.5 - j as f64).collect();
            let command = PlantCommand { run_id: 7, step: 4, stamp_ns: 5, t_ns: 6, force_n: forces.clone() };
            let mut want = vec![WIRE_VERSION, 10, 0, 0, 0];
            want.extend(7u64.to_le_bytes());
            want.extend(4u64.to_le_bytes());
            want.extend(5i64.to_le_bytes());
            want.extend(6i64.to_le_bytes());
            want.extend((n as u64).to_le_bytes());
            for f in &forces {
                want.extend(f.to_le_bytes());
            }
            assert_eq!(encode(&Message::PlantCommand(command.clone())), want, "{n} joints");
            assert_eq!(want.len(), 45 + 8 * n);
            let mut nan = state.clone();
            nan.joints[n - 1].v = f64::NAN;
            assert_eq!(decode(&encode(&Message::PlantState(nan))), Err(WireError::NonFinite("v")));
            let mut inf = command.clone();
            inf.force_n[n - 1] = f64::INFINITY;
            assert_eq!(decode(&encode(&Message::PlantCommand(inf))), Err(WireError::NonFinite("force_n")));
        }
        let none = PlantState { run_id: 7, seq: 2, stamp_ns: -3, joints: measured(0) };
        assert_eq!(decode(&encode(&Message::PlantState(none))), Err(WireError::Joints(0)));
        let many = PlantCommand { run_id: 7, step: 4, stamp_ns: 5, t_ns: 6, force_n: vec![0.0; 17].into() };
        assert_eq!(decode(&encode(&Message::PlantCommand(many))), Err(WireError::Joints(17)));
        let none = Force { seq: 1, force_n: PerJoint::new() };
        assert_eq!(decode(&encode(&Message::Force(none))), Err(WireError::Joints(0)));
    }

    #[test]
    fn rejects_what_is_not_a_message() {
        let good = encode(&Message::Master(sample()));
        assert_eq!(decode(&[]), Err(WireError::Empty));
        let mut v1 = good.clone();
        v1[0] = 1;
        assert_eq!(decode(&v1), Err(WireError::Version(1)));
        let mut trailing = good.clone();
        trailing.push(0);
        assert_eq!(decode(&trailing), Err(WireError::Trailing(1)));
        assert!(matches!(decode(&good[..good.len() - 1]), Err(WireError::Malformed(_))));
        assert!(matches!(decode(&[WIRE_VERSION, 200, 0, 0, 0]), Err(WireError::Malformed(_))), "unknown variant");
        let mut nan = joints(3);
        nan.joints[2].v = f64::NAN;
        let nan = encode(&Message::Slave(nan));
        assert_eq!(decode(&nan), Err(WireError::NonFinite("v")));
        let mut bad_state = sample();
        bad_state.joints[0].words[4] = f64::NEG_INFINITY;
        assert_eq!(decode(&encode(&Message::Master(bad_state))), Err(WireError::NonFinite("words")));
        let mut bad_bool = good.clone();
        bad_bool[41] = 2; // sync.safe
        assert!(matches!(decode(&bad_bool), Err(WireError::Malformed(_))), "a bool is 0 or 1");
        let inf = encode(&Message::Force(Force { seq: 1, force_n: [0.0, f64::INFINITY].into_iter().collect() }));
        assert_eq!(decode(&inf), Err(WireError::NonFinite("force_n")));
        assert_eq!(decode(&vec![1u8; MAX_MESSAGE_BYTES + 1]), Err(WireError::Oversized(MAX_MESSAGE_BYTES + 1)));
    }

    #[test]
    fn round_trips_every_kind() {
        let messages = [
            Message::Master(sample()),
            Message::Slave(sample()),
            Message::Hello(Hello {
                run_id: 1,
                role: Role::Slave,
                param_hash: 42,
                params: vec![("master.Mm".into(), "0.03".into())],
                running: true,
            }),
            Message::Start(Start {
                run_id: 1,
                start_unix_ns: 1_700_000_000_000_000_000,
                step_ns: 1_000_000,
                last_step: 3_600_000,
            }),
            Message::Ack(Ack { run_id: 1, role: Role::Emulator, start_unix_ns: 5 }),
            Message::Force(Force { seq: 9, force_n: [-3.5, 2.0].into_iter().collect() }),
            Message::Bye { run_id: 1, role: Role::Master },
            Message::ClockRequest(ClockRequest { run_id: 1, role: Role::Slave, seq: 4, t1_ns: 10 }),
            Message::ClockReply(ClockReply {
                run_id: 1,
                role: Role::Emulator,
                seq: 4,
                t1_ns: 10,
                t2_ns: 11,
                t3_ns: 12,
            }),
            Message::PlantState(PlantState { run_id: 1, seq: 2, stamp_ns: 3, joints: measured(2) }),
            Message::PlantCommand(PlantCommand {
                run_id: 1,
                step: 2,
                stamp_ns: 3,
                t_ns: 4,
                force_n: [5.0, 6.0].into_iter().collect(),
            }),
        ];
        for m in messages {
            assert_eq!(decode(&encode(&m)).unwrap(), m);
        }
    }

    /// A fuzzer for the decoder: random byte strings and mutations (flipped bytes,
    /// truncations, extensions) of every kind of valid message. Nothing may panic, and
    /// whatever decodes must be finite and re-encode to the very same bytes. The number
    /// of inputs is `TELEOP_FUZZ_CASES` (20 000 unless set; docs/src/reliability.md).
    #[test]
    fn fuzz_the_decoder() {
        let cases: u64 = std::env::var("TELEOP_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(20_000);
        let seeds = [
            encode(&Message::Master(sample())),
            encode(&Message::Slave(sample())),
            encode(&Message::Hello(Hello {
                run_id: 1,
                role: Role::Master,
                param_hash: 2,
                params: vec![("a".into(), "1".into())],
                running: false,
            })),
            encode(&Message::Start(Start { run_id: 1, start_unix_ns: 3, step_ns: 1, last_step: 2 })),
            encode(&Message::Ack(Ack { run_id: 1, role: Role::Slave, start_unix_ns: 3 })),
            encode(&Message::Force(Force { seq: 1, force_n: [2.0].into_iter().collect() })),
            encode(&Message::Bye { run_id: 1, role: Role::Emulator }),
            encode(&Message::ClockRequest(ClockRequest { run_id: 1, role: Role::Slave, seq: 1, t1_ns: 2 })),
            encode(&Message::ClockReply(ClockReply {
                run_id: 1,
                role: Role::Slave,
                seq: 1,
                t1_ns: 2,
                t2_ns: 3,
                t3_ns: 4,
            })),
            encode(&Message::PlantState(PlantState { run_id: 1, seq: 2, stamp_ns: 3, joints: measured(2) })),
            encode(&Message::PlantCommand(PlantCommand {
                run_id: 1,
                step: 2,
                stamp_ns: 3,
                t_ns: 4,
                force_n: [5.0, 6.0].into_iter().collect(),
            })),
        ];
        let mut rng = crate::channel::Rng::new(0x5eed);
        let (mut decoded, mut rejected) = (0u64, 0u64);
        for _ in 0..cases {
            let mut bytes = if rng.next_u64() % 4 == 0 {
                let n = (rng.next_u64() % 128) as usize;
                (0..n).map(|_| rng.next_u64() as u8).collect::<Vec<u8>>()
            } else {
                seeds[(rng.next_u64() % seeds.len() as u64) as usize].clone()
            };
            match rng.next_u64() % 4 {
                0 if !bytes.is_empty() => bytes.truncate((rng.next_u64() % bytes.len() as u64) as usize),
                1 => bytes.extend((0..rng.next_u64() % 8).map(|_| rng.next_u64() as u8)),
                _ => {
                    for _ in 0..1 + rng.next_u64() % 3 {
                        if !bytes.is_empty() {
                            let i = (rng.next_u64() % bytes.len() as u64) as usize;
                            bytes[i] = rng.next_u64() as u8;
                        }
                    }
                }
            }
            match decode(&bytes) {
                Ok(m) => {
                    decoded += 1;
                    assert_eq!(encode(&m), bytes, "one encoding per message");
                    assert!(check_finite(&m).is_ok());
                }
                Err(_) => rejected += 1,
            }
        }
        eprintln!("fuzzed the decoder with {cases} inputs: {decoded} decoded (and re-encoded identically), {rejected} rejected");
        assert_eq!(decoded + rejected, cases);
        assert!(decoded > 0 && rejected > 0, "both outcomes exercised: {decoded} decoded, {rejected} rejected");
    }

    proptest! {
        #[test]
        fn samples_round_trip(run_id: u64, seq: u64, stamp_ns: i64, x in -1e9f64..1e9, v in -1e9f64..1e9, f in -1e9f64..1e9, d in -1i64..i64::MAX) {
            let joint = JointSample { x, v, force: f, words: [x; 6] };
            let sync = SyncInfo { epoch: seq as u32, ..SyncInfo::default() };
            let s = Sample { run_id, seq, stamp_ns, delay_in_ns: d, sync, joints: PerJoint::from_buf([joint]) };
            prop_assert_eq!(decode(&encode(&Message::Slave(s.clone()))).unwrap(), Message::Slave(s));
        }

        /// Arbitrary bytes never panic the decoder, and whatever decodes re-encodes to
        /// the same bytes (there is one encoding per message).
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
            if let Ok(m) = decode(&bytes) {
                prop_assert_eq!(encode(&m), bytes);
            }
        }

        /// Mutating one byte of a valid sample either fails to decode or decodes to
        /// something that re-encodes to the mutated bytes.
        #[test]
        fn mutated_samples_are_rejected_or_exact(pos in 0usize..sample_bytes(1), byte: u8) {
            let mut bytes = encode(&Message::Master(sample()));
            bytes[pos] = byte;
            if let Ok(m) = decode(&bytes) {
                prop_assert_eq!(encode(&m), bytes);
            }
        }
    }
}
