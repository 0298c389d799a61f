//! The trace one side of a networked run writes, one row per recorded step.

use super::{flag, nanos, secs, Record};
use crate::law::{Energy, Port};
use crate::node::{Telemetry, UsedDelays};
use serde::{Deserialize, Serialize};

/// One step of one side. `force` is Fh on the master and Fe on the slave; `age_in_s`
/// the age of the freshest received sample the node used; `that_*_s` the delays it
/// used; `measured_delay_s` is receive time minus stamp of the freshest received sample;
/// `lateness_s` how late the step started after its deadline; `compute_s` how long the
/// step took; `safe` is 1 in safe mode, `epoch` the predictor copies' epoch
/// ([`crate::align`]); `clock_offset_s` the clock offset applied at the step (this
/// process's clock minus the master's, which is the reference: 0 on the master) and
/// `clock_offset_err_s` its error bound. With an external plant ([`crate::plant`]),
/// `device_age_s` is the age of the device's freshest measured state the step used
/// (NaN before one has come, and for a simulated plant), `device_fault` 1 when it was
/// missing or older than the plant's `state_timeout_s`, and `u` the command sent to the
/// device. `port_v`, `port_f` are the side's port to the channel, `power` the power into
/// the channel there, `e_in`, `e_out` its energy counters over `[0, t)` (as the
/// simulation trace's `_m`/`_s` columns, docs/model.md "Energy"). Every time is on the
/// master's clock. A side of `J` joints writes `J` rows a step, alike in the side's
/// columns, `joint` 0 to `J - 1`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct SideRow {
    pub t_s: f64,
    pub x: f64,
    pub v: f64,
    pub force: f64,
    pub u: f64,
    pub xmhat: f64,
    pub vmhat: f64,
    pub xshat: f64,
    pub vshat: f64,
    pub age_in_s: f64,
    pub that_m2s_s: f64,
    pub that_s2m_s: f64,
    pub measured_delay_s: f64,
    pub lateness_s: f64,
    pub compute_s: f64,
    #[serde(with = "flag")]
    pub safe: bool,
    pub epoch: u32,
    pub clock_offset_s: f64,
    pub clock_offset_err_s: f64,
    pub device_age_s: f64,
    #[serde(with = "flag")]
    pub device_fault: bool,
    pub port_v: f64,
    pub port_f: f64,
    pub power: f64,
    pub e_in: f64,
    pub e_out: f64,
    pub joint: u32,
}

impl Record for SideRow {
    const WHAT: &'static str = "side trace";
    /// 2: `device_age_s` and `device_fault` added; 3: the port and energy columns; 4:
    /// `joint`.
    const VERSION: u32 = 4;
    /// A trace of version 1 (from before external plants) is a simulated plant's; the
    /// energy of versions 1 and 2 was not recorded; before version 4 a side had one joint.
    const ADDED_COLUMNS_DEFAULT: &'static [&'static [&'static str]] = &[&["NaN", "0"], &["NaN"; 5], &["0"]];
}

impl SideRow {
    /// The row of a step: the node's telemetry `t` and the loop's own figures (ns).
    pub fn new(
        t: &Telemetry,
        measured_delay_ns: Option<i64>,
        lateness_ns: i64,
        compute_ns: i64,
        clock_offset_ns: Option<i64>,
        clock_offset_err_ns: Option<i64>,
    ) -> Self {
        Self {
            t_s: t.t_ns as f64 * 1e-9,
            x: t.x,
            v: t.v,
            force: t.force,
            u: t.u,
            xmhat: t.xmhat,
            vmhat: t.vmhat,
            xshat: t.xshat,
            vshat: t.vshat,
            age_in_s: secs(t.age_ns),
            that_m2s_s: secs(t.used.m2s_ns),
            that_s2m_s: secs(t.used.s2m_ns),
            measured_delay_s: secs(measured_delay_ns),
            lateness_s: lateness_ns as f64 * 1e-9,
            compute_s: compute_ns as f64 * 1e-9,
            safe: t.safe,
            epoch: t.epoch,
            clock_offset_s: secs(clock_offset_ns),
            clock_offset_err_s: secs(clock_offset_err_ns),
            device_age_s: secs(t.device_age_ns),
            device_fault: t.device_fault,
            port_v: t.port.v,
            port_f: t.port.f,
            power: t.power,
            e_in: t.energy.e_in,
            e_out: t.energy.e_out,
            joint: 0,
        }
    }

    /// This row as joint `joint`'s (from 0).
    pub fn of_joint(self, joint: usize) -> Self {
        Self { joint: joint as u32, ..self }
    }

    /// The node's telemetry part, as recorded (times rounded to ns).
    pub fn telemetry(&self) -> Telemetry {
        Telemetry {
            t_ns: (self.t_s * 1e9).round() as i64,
            x: self.x,
            v: self.v,
            force: self.force,
            u: self.u,
            xmhat: self.xmhat,
            vmhat: self.vmhat,
            xshat: self.xshat,
            vshat: self.vshat,
            age_ns: nanos(self.age_in_s),
            used: UsedDelays { m2s_ns: nanos(self.that_m2s_s), s2m_ns: nanos(self.that_s2m_s) },
            safe: self.safe,
            epoch: self.epoch,
            port: Port { v: self.port_v, f: self.port_f },
            power: self.power,
            energy: Energy { e_in: self.e_in, e_out: self.e_out },
            device_age_ns: nanos(self.device_age_s),
            device_fault: self.device_fault,
        }
    }

    /// The step's telemetry alone: the loop's figures left out (as none or zero), so
    /// that a replay, which has no loop, can be compared with the recording.
    pub fn node_part(&self) -> Self {
        Self::new(&self.telemetry(), None, 0, 0, None, None).of_joint(self.joint as usize)
    }

    /// Whether the row has its port and energy (a trace of version 3 or later): a
    /// recording of an earlier version has all five `NaN`.
    pub fn has_energy(&self) -> bool {
        ![self.port_v, self.port_f, self.power, self.e_in, self.e_out].iter().all(|v| v.is_nan())
    }

    /// This row without its port and energy, as a trace of version 2 reads.
    pub fn without_energy(self) -> Self {
        let nan = f64::NAN;
        Self { port_v: nan, port_f: nan, power: nan, e_in: nan, e_out: nan, ..self }
    }
}
