//! The Zenoh end of a ROS 2 robot as the slave's plant (`[slave.plant] kind = "ros2"`),
//! over the keys rmw_zenoh (Jazzy) gives its topics (`common::ros2`): the robot's
//! `sensor_msgs/msg/JointState` come in on the state topic's key (CDR; the configured
//! joints' positions, velocities and efforts, found by name, stamped by the header; a
//! message missing one of them is foreign), the side's commands go out as
//! `std_msgs/msg/Float64MultiArray` (every joint's effort, in the configured order) on
//! its forward effort controller's command topic, each with rmw_zenoh's attachment; the side
//! declares the liveliness tokens of a node `teleop_slave` with that subscription and
//! that publisher, so that ROS 2 tools list them.

use super::plant::{Commands, PlantCounters, PlantLink};
use super::stepper::Inbound;
use crate::clock::LocalClock;
use anyhow::anyhow;
use common::plant::PlantState;
use common::ros2::{self, Attachment, EntityKind, Float64MultiArray, JointError, JointState, RosNode};
use common::scenario::Ros2Spec;
use common::wire::PlantCommand;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::Sender;
use std::sync::Arc;

/// The entity ids of the side's node: its subscription and its publisher.
const SUBSCRIPTION_ID: u32 = 10;
const PUBLISHER_ID: u32 = 11;

/// A ROS 2 publisher's state: its GID and its liveliness tokens (held while it lives).
#[derive(Debug)]
pub struct Ros2Out {
    gid: [u8; 16],
    _tokens: Vec<zenoh::liveliness::LivelinessToken>,
}

impl Ros2Out {
    /// The payload and attachment of a command.
    pub fn command(&self, c: &PlantCommand) -> (Vec<u8>, Vec<u8>) {
        let msg = Float64MultiArray { data: c.force_n.to_vec(), ..Default::default() };
        let a = Attachment { sequence: c.step as i64, source_timestamp_ns: c.stamp_ns, gid: self.gid };
        (ros2::to_cdr(&msg), a.to_bytes())
    }
}

/// Declares liveliness tokens of `node` and its entities on `session`.
pub async fn tokens(
    session: &zenoh::Session,
    node: &RosNode,
    entities: &[(u32, EntityKind, &str, &ros2::RosType)],
) -> anyhow::Result<Vec<zenoh::liveliness::LivelinessToken>> {
    let mut keys = vec![node.token()];
    keys.extend(
        entities.iter().map(|(id, kind, topic, ty)| node.entity_token(*id, *kind, topic, ty, ros2::QOS_KEEP_LAST_10)),
    );
    let mut out = Vec::new();
    for key in keys {
        let token = session.liveliness().declare_token(key.clone()).await;
        out.push(token.map_err(|e| anyhow!("cannot declare the liveliness token {key}: {e}"))?);
    }
    Ok(out)
}

/// Opens the ROS 2 robot's topics for the slave; states go to `tx` for the loop.
pub async fn open(
    session: &zenoh::Session,
    spec: &Ros2Spec,
    run_id: u64,
    clock: LocalClock,
    tx: Sender<Inbound>,
) -> anyhow::Result<PlantLink> {
    let state_key = ros2::topic_key(spec.domain_id, &spec.state_topic, &ros2::JOINT_STATE);
    let command_key = ros2::topic_key(spec.domain_id, &spec.command_topic, &ros2::FLOAT64_MULTI_ARRAY);
    let counters = Arc::new(PlantCounters::default());
    let (c, names, seq) = (counters.clone(), spec.joints.clone(), AtomicU64::new(0));
    let states = session
        .declare_subscriber(state_key.clone())
        .callback(move |sample| {
            let recv = clock.now_ns();
            c.received.fetch_add(1, Ordering::Relaxed);
            let state = ros2::from_cdr::<JointState>(&sample.payload().to_bytes()).map(|js| js.plant_state(&names));
            match state {
                Ok(Ok(s)) => {
                    let stamp_ns = s.stamp_ns.saturating_add(clock.artificial_offset_ns);
                    let state = PlantState { run_id, seq: seq.fetch_add(1, Ordering::Relaxed), stamp_ns, ..s };
                    let _ = tx.send(Inbound::Plant(recv, state));
                }
                Ok(Err(JointError::NonFinite(_))) | Err(_) => drop(c.undecodable.fetch_add(1, Ordering::Relaxed)),
                Ok(Err(_)) => drop(c.foreign.fetch_add(1, Ordering::Relaxed)),
            }
        })
        .await
        .map_err(|e| anyhow!("cannot subscribe to {state_key}: {e}"))?;
    let commands = crate::net::real_time_publisher(session, command_key).await?;
    let node = RosNode {
        domain_id: spec.domain_id,
        session_id: session.zid().to_string(),
        node_id: 0,
        name: "teleop_slave".into(),
    };
    let tokens = tokens(
        session,
        &node,
        &[
            (SUBSCRIPTION_ID, EntityKind::Subscription, &spec.state_topic, &ros2::JOINT_STATE),
            (PUBLISHER_ID, EntityKind::Publisher, &spec.command_topic, &ros2::FLOAT64_MULTI_ARRAY),
        ],
    )
    .await?;
    let out = Ros2Out { gid: node.gid(PUBLISHER_ID), _tokens: tokens };
    Ok(PlantLink { _states: states, commands, counters, clock, sent: 0, encoding: Commands::Ros2(out) })
}

/// `[ros2_watch]`: a side's state as `sensor_msgs/msg/JointState` on
/// `/teleop/<side>/joint_state` (the joint named after the side: position, velocity,
/// and the force on the plant from outside as effort) and, on the master, the force it
/// reflects as `geometry_msgs/msg/WrenchStamped` on `/teleop/master/reflected_force`
/// (`wrench.torque.z`, N m: the master's control minus its own impedance terms,
/// `um + alpha Fh + Bm vm + Km xm`, 0 in safe mode), every `every` steps, from a node
/// `teleop_<side>_watch` whose publishers have liveliness tokens.
#[derive(Debug)]
pub struct Watch {
    side: &'static str,
    every: i64,
    params: common::model::Params,
    state: (zenoh::pubsub::Publisher<'static>, [u8; 16]),
    reflected: Option<(zenoh::pubsub::Publisher<'static>, [u8; 16])>,
    _tokens: Vec<zenoh::liveliness::LivelinessToken>,
}

impl Watch {
    pub const STATE_ID: u32 = 10;
    pub const REFLECTED_ID: u32 = 11;

    /// The topics of `side` (`master` or `slave`).
    pub fn topics(side: &str) -> (String, String) {
        (format!("/teleop/{side}/joint_state"), "/teleop/master/reflected_force".to_string())
    }

    pub async fn open(
        session: &zenoh::Session,
        side: &'static str,
        spec: &common::scenario::Ros2WatchSpec,
        params: common::model::Params,
    ) -> anyhow::Result<Self> {
        let (state_topic, reflected_topic) = Self::topics(side);
        let d = spec.domain_id;
        let node = RosNode {
            domain_id: d,
            session_id: session.zid().to_string(),
            node_id: 1,
            name: format!("teleop_{side}_watch"),
        };
        let mut entities = vec![(Self::STATE_ID, EntityKind::Publisher, state_topic.as_str(), &ros2::JOINT_STATE)];
        if side == "master" {
            entities.push((Self::REFLECTED_ID, EntityKind::Publisher, reflected_topic.as_str(), &ros2::WRENCH_STAMPED));
        }
        let tokens = tokens(session, &node, &entities).await?;
        let state =
            crate::net::real_time_publisher(session, ros2::topic_key(d, &state_topic, &ros2::JOINT_STATE)).await?;
        let reflected = if side == "master" {
            let key = ros2::topic_key(d, &reflected_topic, &ros2::WRENCH_STAMPED);
            Some((crate::net::real_time_publisher(session, key).await?, node.gid(Self::REFLECTED_ID)))
        } else {
            None
        };
        let every = spec.every as i64;
        Ok(Self { side, every, params, state: (state, node.gid(Self::STATE_ID)), reflected, _tokens: tokens })
    }

    /// After a step: publishes when one is due (`stamp_ns`: the step's instant, Unix),
    /// every joint's state in `joints` (named `<side>` for one joint, `<side>_joint<k>`
    /// for several) and the first joint's reflected force.
    pub fn step(&self, step: i64, stamp_ns: i64, joints: &[common::node::Telemetry]) {
        use zenoh::Wait;
        if step % self.every != 0 {
            return;
        }
        let t = &joints[0];
        let name = |k: usize| match joints.len() {
            1 => self.side.to_string(),
            _ => format!("{}_joint{}", self.side, k + 1),
        };
        let header = ros2::Header { stamp: ros2::Time::from_unix_ns(stamp_ns), frame_id: String::new() };
        let attachment =
            |gid| Attachment { sequence: step / self.every, source_timestamp_ns: stamp_ns, gid }.to_bytes();
        let js = JointState {
            header: header.clone(),
            name: (0..joints.len()).map(name).collect(),
            position: joints.iter().map(|t| t.x).collect(),
            velocity: joints.iter().map(|t| t.v).collect(),
            effort: joints.iter().map(|t| t.force).collect(),
        };
        let _ = self.state.0.put(ros2::to_cdr(&js)).attachment(attachment(self.state.1)).wait();
        if let Some((publisher, gid)) = &self.reflected {
            let p = &self.params;
            let reflected = if t.safe { 0.0 } else { t.u + p.alpha * t.force + p.bm * t.v + p.km * t.x };
            let torque = ros2::Vector3 { x: 0.0, y: 0.0, z: reflected };
            let w = ros2::WrenchStamped { header, wrench: ros2::Wrench { force: ros2::Vector3::default(), torque } };
            let _ = publisher.put(ros2::to_cdr(&w)).attachment(attachment(*gid)).wait();
        }
    }
}
