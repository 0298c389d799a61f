//! The trace `teleop sim` and `teleop run` write: both sides and the target at every
//! step, one row per scheme and step.

use super::{secs, Record};
use crate::sim::Row;
use serde::{Deserialize, Serialize};

/// One step of one scheme: `scheme` is the scheme's file name; `_m`/`_s` name the side
/// whose copy a prediction is, `_r` the delay-free target, `exm`/`exs` the errors from
/// it; `age_m2s_s` is the age of the slave's freshest master sample and `age_s2m_s` the
/// master's freshest slave sample; `that_<side>_<direction>_s` the delay the side used;
/// `port_v_<side>`, `port_f_<side>` the side's port to the channel, `power_<side>` the
/// power into the channel there, `e_in_<side>`, `e_out_<side>` its energy counters over
/// `[0, t)` and `e_channel` the energy stored in the channel, `e_in_m + e_in_s - e_out_m
/// - e_out_s` (docs/model.md, "Energy").
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TraceRow {
    pub scheme: String,
    pub t_s: f64,
    pub xm: f64,
    pub vm: f64,
    pub xs: f64,
    pub vs: f64,
    pub fh: f64,
    pub fe: f64,
    pub um: f64,
    pub us: f64,
    pub xm_r: f64,
    pub vm_r: f64,
    pub xs_r: f64,
    pub vs_r: f64,
    pub exm: f64,
    pub exs: f64,
    pub xmhat_m: f64,
    pub vmhat_m: f64,
    pub xshat_m: f64,
    pub vshat_m: f64,
    pub xmhat_s: f64,
    pub vmhat_s: f64,
    pub xshat_s: f64,
    pub vshat_s: f64,
    pub delay_m2s_s: f64,
    pub delay_s2m_s: f64,
    pub age_m2s_s: f64,
    pub age_s2m_s: f64,
    pub that_m_m2s_s: f64,
    pub that_m_s2m_s: f64,
    pub that_s_m2s_s: f64,
    pub that_s_s2m_s: f64,
    pub port_v_m: f64,
    pub port_f_m: f64,
    pub power_m: f64,
    pub e_in_m: f64,
    pub e_out_m: f64,
    pub port_v_s: f64,
    pub port_f_s: f64,
    pub power_s: f64,
    pub e_in_s: f64,
    pub e_out_s: f64,
    pub e_channel: f64,
}

impl Record for TraceRow {
    const WHAT: &'static str = "simulation trace";
    /// Version 1 ended at `that_s_s2m_s`; version 2 appends the energy columns.
    const VERSION: u32 = 2;
}

impl TraceRow {
    pub fn new(scheme: &str, r: &Row) -> Self {
        let mut row = Self::default();
        row.set(scheme, r);
        row
    }

    /// This row made the row of `scheme` at `r`, keeping its `scheme` string's memory.
    pub fn set(&mut self, scheme: &str, r: &Row) {
        let (m, s) = (&r.master, &r.slave);
        let mut name = std::mem::take(&mut self.scheme);
        name.clear();
        name.push_str(scheme);
        *self = Self {
            scheme: name,
            t_s: r.t_ns as f64 * 1e-9,
            xm: m.x,
            vm: m.v,
            xs: s.x,
            vs: s.v,
            fh: m.force,
            fe: s.force,
            um: m.u,
            us: s.u,
            xm_r: r.target.xm,
            vm_r: r.target.vm,
            xs_r: r.target.xs,
            vs_r: r.target.vs,
            exm: r.exm(),
            exs: r.exs(),
            xmhat_m: m.xmhat,
            vmhat_m: m.vmhat,
            xshat_m: m.xshat,
            vshat_m: m.vshat,
            xmhat_s: s.xmhat,
            vmhat_s: s.vmhat,
            xshat_s: s.xshat,
            vshat_s: s.vshat,
            delay_m2s_s: r.delay_m2s_s,
            delay_s2m_s: r.delay_s2m_s,
            age_m2s_s: secs(s.age_ns),
            age_s2m_s: secs(m.age_ns),
            that_m_m2s_s: secs(m.used.m2s_ns),
            that_m_s2m_s: secs(m.used.s2m_ns),
            that_s_m2s_s: secs(s.used.m2s_ns),
            that_s_s2m_s: secs(s.used.s2m_ns),
            port_v_m: m.port.v,
            port_f_m: m.port.f,
            power_m: m.power,
            e_in_m: m.energy.e_in,
            e_out_m: m.energy.e_out,
            port_v_s: s.port.v,
            port_f_s: s.port.f,
            power_s: s.power,
            e_in_s: s.energy.e_in,
            e_out_s: s.energy.e_out,
            e_channel: r.channel_energy(),
        };
    }
}
