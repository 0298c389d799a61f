//! `teleop device SCENARIO --role slave --ros2`: a simulated ros2_control robot, the
//! slave's plant when the scenario's `[slave.plant] kind = "ros2"`, speaking ROS 2 over
//! rmw_zenoh's keys (`common::ros2`) as a real robot's ROS 2 stack would: it subscribes
//! to its forward effort controller's command topic (`std_msgs/msg/Float64MultiArray`,
//! one effort per configured joint, in their order; a command of another length is
//! dropped), holds the latest command, and at its own rate publishes
//! `sensor_msgs/msg/JointState` (every joint's name, position, velocity, and the
//! environment's force as its effort, stamped with the host clock),
//! each with rmw_zenoh's attachment; its node `teleop_robot` declares the liveliness
//! tokens of its publisher and its subscription.
//!
//! ROS 2 messages carry no run: the robot's time starts at the first command it
//! receives (for the environment's disturbance, if the scenario has one), and any
//! Float64MultiArray on the command topic is taken (ROS 2 has no way to tell them apart).

use crate::device::{drive, DeviceArgs, Latest, Stepping};
use crate::Failure;
use anyhow::anyhow;
use common::ros2::{self, Attachment, EntityKind, Float64MultiArray, Header, JointState, RosNode, Time};
use common::scenario::Scenario;
use zenoh::Wait;

const PUBLISHER_ID: u32 = 10;
const SUBSCRIPTION_ID: u32 = 11;

pub fn run(args: &DeviceArgs, scenario: &Scenario) -> Result<(), Failure> {
    let spec = scenario.ros2().ok_or_else(|| {
        Failure::Input(anyhow!(
            "--ros2: the scenario's [slave.plant] kind is \"{}\", not \"ros2\"",
            scenario.slave_plant.kind.name()
        ))
    })?;
    let state_key = ros2::topic_key(spec.domain_id, &spec.state_topic, &ros2::JOINT_STATE);
    let command_key = ros2::topic_key(spec.domain_id, &spec.command_topic, &ros2::FLOAT64_MULTI_ARRAY);
    let joints = spec.joints.len();
    let (session, inbox, sub) = crate::device::open(args, &command_key, move |sample, recv_ns, held| {
        let attachment = sample.attachment().map(|a| a.to_bytes());
        let a = Attachment::from_bytes(attachment.as_deref()?).ok()?;
        let c = ros2::from_cdr::<Float64MultiArray>(&sample.payload().to_bytes()).ok()?;
        if c.data.len() != joints || !c.data.iter().all(|f| f.is_finite()) {
            return None;
        }
        let force_n = c.data.into_iter().collect();
        let start_ns = held.map_or(recv_ns, |l| l.start_ns);
        Some((Latest { force_n, recv_ns, start_ns, order: a.sequence }, a.source_timestamp_ns))
    })?;
    let publisher = runtime::net::real_time(&session, state_key.clone())
        .wait()
        .map_err(|e| anyhow!("cannot declare {state_key}: {e}"))?;
    let node = RosNode {
        domain_id: spec.domain_id,
        session_id: session.zid().to_string(),
        node_id: 0,
        name: "teleop_robot".into(),
    };
    let mut tokens = Vec::new();
    for key in [
        node.token(),
        node.entity_token(
            PUBLISHER_ID,
            EntityKind::Publisher,
            &spec.state_topic,
            &ros2::JOINT_STATE,
            ros2::QOS_KEEP_LAST_10,
        ),
        node.entity_token(
            SUBSCRIPTION_ID,
            EntityKind::Subscription,
            &spec.command_topic,
            &ros2::FLOAT64_MULTI_ARRAY,
            ros2::QOS_KEEP_LAST_10,
        ),
    ] {
        tokens.push(session.liveliness().declare_token(key.clone()).wait().map_err(|e| anyhow!("{key}: {e}"))?);
    }
    let gid = node.gid(PUBLISHER_ID);
    let names = spec.joints.join(", ");
    tracing::info!("ROS 2 robot on {state_key} at {} Hz (joints {names}), waiting for commands", args.rate);
    let stepping = Stepping::of(scenario, common::role::Role::Slave, args.rate);
    let outcome = drive(args, stepping, &inbox, &command_key, |seq, now, joints| {
        let msg = JointState {
            header: Header { stamp: Time::from_unix_ns(now), frame_id: String::new() },
            name: spec.joints.clone(),
            position: joints.iter().map(|j| j.x).collect(),
            velocity: joints.iter().map(|j| j.v).collect(),
            effort: joints.iter().map(|j| j.force_n).collect(),
        };
        let attachment = Attachment { sequence: seq as i64, source_timestamp_ns: now, gid };
        let _ = publisher.put(ros2::to_cdr(&msg)).attachment(attachment.to_bytes()).wait();
    });
    drop(tokens);
    drop(sub);
    let _ = session.close().wait();
    let published = outcome?;
    inbox.lock().unwrap_or_else(|e| e.into_inner()).report("ROS 2 robot", published);
    Ok(())
}
