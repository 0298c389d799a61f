//! A side's `sensor_msgs/msg/JointState` topic (`joint_states` under the side's prefix):
//! every joint of a recorded step in one message, as an arm's recording has it, so that
//! Foxglove and ROS 2 tools plot and animate every joint without knowing our schemas.
//! A message's entries are the step's joints in joint order, each named, with the
//! position, velocity and effort (the force on the plant from outside: the operator's on
//! the master, the environment's on the slave); the header's stamp is the step's run
//! time, the message's log time (docs/src/reference/files.md, "Joint states").

use super::{McapFile, RawChannel};
use common::output::topics::{Fields, Value};
use common::role::Role;
use common::ros2::{Header, JointState, Time, JOINT_STATE};
use common::scenario::Scenario;
use std::io::Write;

/// The topic's name under a side's prefix: `/master/joint_states`,
/// `/<scheme>/slave/joint_states`, `/<scheme>/sides/slave/joint_states`.
pub const JOINT_STATES: &str = "joint_states";

/// The `ros2msg` definition of `sensor_msgs/msg/JointState`: its fields, then each
/// message it uses after a separator line and `MSG: <type>` (the fields only, without
/// the comments of the `.msg` files).
pub const JOINT_STATE_SCHEMA: &str = "\
std_msgs/Header header
string[] name
float64[] position
float64[] velocity
float64[] effort
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
";

/// One joint of a side at a step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct JointValue {
    pub position: f64,
    pub velocity: f64,
    /// The force on the plant from outside: `Fh` on the master, `Fe` on the slave.
    pub effort: f64,
}

/// The name of joint `j` (from 0) when `names` has none for it: `joint1`, `joint2`, ...
pub fn default_joint_name(j: usize) -> String {
    format!("joint{}", j + 1)
}

/// The JointState names of side `role`'s joints, in joint order: a ROS 2 slave's
/// `[slave.plant.ros2] joints`, otherwise `joint1`, `joint2`, ...
pub fn joint_names(scenario: &Scenario, role: Role) -> Vec<String> {
    match (role, scenario.ros2()) {
        (Role::Slave, Some(ros2)) => ros2.joints,
        _ => (0..scenario.joint_count()).map(default_joint_name).collect(),
    }
}

/// A side's JointState topic being written: the joints of a step gathered into one
/// message, written when a row of the next step comes (another log time, or a joint not
/// after the last one) or at [`JointStates::flush`]. A joint whose row was lost is
/// missing from its step's message, whose entries stay named.
#[derive(Debug)]
pub struct JointStates {
    channel: RawChannel,
    /// The names of the joints, in joint order; a joint past them is `jointN`.
    names: Vec<String>,
    /// The pending step's entries; `name` may hold more, kept from the last message.
    msg: JointState,
    /// The pending step's log time and the last joint added, if it has one.
    pending: Option<(u64, usize)>,
    /// Messages written.
    messages: u64,
}

impl JointStates {
    /// Declares the topic `topic` in `f`, its joints named `names` in joint order.
    pub fn declare<W: Write>(f: &mut McapFile<W>, topic: &str, names: Vec<String>) -> anyhow::Result<Self> {
        let channel = f.declare_raw(topic, JOINT_STATE.name, JOINT_STATE_SCHEMA)?;
        Ok(Self { channel, names, msg: JointState::default(), pending: None, messages: 0 })
    }

    /// Adds joint `joint` (from 0) of the step at `log_time_ns` of run time (a
    /// negative one is logged at 0), writing the pending step first if this is another.
    pub fn push<W: Write>(
        &mut self,
        f: &mut McapFile<W>,
        log_time_ns: i64,
        joint: usize,
        value: JointValue,
    ) -> anyhow::Result<()> {
        let t = u64::try_from(log_time_ns).unwrap_or(0);
        if self.pending.is_some_and(|(at, last)| at != t || joint <= last) {
            self.flush(f)?;
        }
        let m = &mut self.msg;
        let k = m.position.len();
        let named = |n: &String| match self.names.get(joint) {
            Some(name) => n == name,
            None => *n == default_joint_name(joint),
        };
        if !m.name.get(k).is_some_and(named) {
            m.name.truncate(k);
            m.name.push(self.names.get(joint).cloned().unwrap_or_else(|| default_joint_name(joint)));
        }
        m.position.push(value.position);
        m.velocity.push(value.velocity);
        m.effort.push(value.effort);
        self.pending = Some((t, joint));
        Ok(())
    }

    /// Writes the pending step's message, if there is one.
    pub fn flush<W: Write>(&mut self, f: &mut McapFile<W>) -> anyhow::Result<()> {
        let Some((t, _)) = self.pending.take() else { return Ok(()) };
        let m = &mut self.msg;
        m.name.truncate(m.position.len());
        m.header = Header { stamp: stamp(t), frame_id: String::new() };
        let written = f.write_raw(self.channel, t, &common::ros2::to_cdr(m));
        m.position.clear();
        m.velocity.clear();
        m.effort.clear();
        self.messages += 1;
        written
    }

    /// The number of messages written.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// One whole step: its joints in joint order, in one message written now.
    pub fn step<W: Write>(
        &mut self,
        f: &mut McapFile<W>,
        log_time_ns: i64,
        joints: impl IntoIterator<Item = JointValue>,
    ) -> anyhow::Result<()> {
        self.flush(f)?;
        for (j, value) in joints.into_iter().enumerate() {
            self.push(f, log_time_ns, j, value)?;
        }
        self.flush(f)
    }
}

/// A log time (ns of run time) as a `builtin_interfaces/Time`.
fn stamp(t_ns: u64) -> Time {
    Time { sec: (t_ns / 1_000_000_000) as i32, nanosec: (t_ns % 1_000_000_000) as u32 }
}

/// A JointState read back as fields in the message's order, each named by its path:
/// `header.stamp.sec` (as an `I64`), `header.stamp.nanosec`, `header.frame_id`, then
/// `name[0]`, `name[1]`, ..., `position[0]`, ..., `velocity[0]`, ..., `effort[0]`, ...
pub fn fields(msg: &JointState) -> Fields {
    let mut out: Fields = vec![
        ("header.stamp.sec".into(), Value::I64(msg.header.stamp.sec.into())),
        ("header.stamp.nanosec".into(), Value::U32(msg.header.stamp.nanosec)),
        ("header.frame_id".into(), Value::Str(msg.header.frame_id.clone())),
    ];
    out.extend(msg.name.iter().enumerate().map(|(i, n)| (format!("name[{i}]"), Value::Str(n.clone()))));
    for (array, values) in [("position", &msg.position), ("velocity", &msg.velocity), ("effort", &msg.effort)] {
        out.extend(values.iter().enumerate().map(|(i, v)| (format!("{array}[{i}]"), Value::F64(*v))));
    }
    out
}
