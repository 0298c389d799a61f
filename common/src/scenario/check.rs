//! Validation helpers: each failure names the field.

use super::*;

/// The checks of a scenario file's values; `base` is the folder its trace paths are
/// relative to.
pub(super) struct Checker<'a> {
    pub(super) base: &'a Path,
}

impl Checker<'_> {
    pub(super) fn finite(&self, field: &str, v: f64) -> Result<f64, FieldError> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(FieldError::new(field, format!("must be a finite number, got {v}")))
        }
    }

    /// `[channel]` resolved: each direction's loss model and blackout windows (ns).
    pub(super) fn channel(&self, c: &super::ChannelSection) -> Result<[crate::channel::Impairment; 2], FieldError> {
        let one = |dir: &str, loss: &super::LossSpec, windows: &[[f64; 2]]| {
            let p = |name: &str, v: f64| {
                let field = format!("channel.loss_{dir}.{name}");
                if (0.0..=1.0).contains(&v) {
                    Ok(v)
                } else {
                    Err(FieldError::new(&field, format!("a probability must be in [0, 1], got {v}")))
                }
            };
            use crate::channel::Loss;
            let loss = match *loss {
                super::LossSpec::None => Loss::None,
                super::LossSpec::Bernoulli { p: q } => Loss::Bernoulli { p: p("p", q)? },
                super::LossSpec::GilbertElliott { p_gb, p_bg, loss_good, loss_bad } => Loss::GilbertElliott {
                    p_gb: p("p_gb", p_gb)?,
                    p_bg: p("p_bg", p_bg)?,
                    loss_good: p("loss_good", loss_good)?,
                    loss_bad: p("loss_bad", loss_bad)?,
                },
            };
            let blackouts = windows
                .iter()
                .map(|&[a, b]| {
                    if a.is_finite() && b.is_finite() && 0.0 <= a && a < b {
                        Ok(((a * 1e9).round() as i64, (b * 1e9).round() as i64))
                    } else {
                        let why = format!("a window is [from_s, to_s] with 0 <= from_s < to_s, got [{a}, {b}]");
                        Err(FieldError::new(format!("channel.blackout_{dir}"), why))
                    }
                })
                .collect::<Result<_, _>>()?;
            Ok(crate::channel::Impairment { loss, blackouts })
        };
        Ok([one("m2s", &c.loss_m2s, &c.blackout_m2s)?, one("s2m", &c.loss_s2m, &c.blackout_s2m)?])
    }

    pub(super) fn positive(&self, field: &str, v: f64) -> Result<f64, FieldError> {
        if self.finite(field, v)? > 0.0 {
            Ok(v)
        } else {
            Err(FieldError::new(field, format!("must be positive, got {v}")))
        }
    }

    /// `[<side>.plant]`.
    pub(super) fn plant(&self, side: &str, p: &PlantSpec, joints: usize) -> Result<PlantSetup, FieldError> {
        let field = |f: &str| format!("{side}.plant.{f}");
        let timeout = self.positive(&field("state_timeout_s"), p.state_timeout_s)?;
        let limit = self.positive(&field("command_limit"), p.command_limit)?;
        let lead = self.finite(&field("lead_s"), p.lead_s)?;
        if !(0.0..=timeout).contains(&lead) {
            return Err(FieldError::new(
                field("lead_s"),
                format!("must be in [0, state_timeout_s = {timeout}], got {lead}"),
            ));
        }
        if p.kind == PlantKind::Ros2 && side == "master" {
            return Err(FieldError::new(
                field("kind"),
                "\"ros2\" is for the slave only (a robot); the master's device is \"external\"",
            ));
        }
        match (&p.ros2, p.kind) {
            (Some(_), k) if k != PlantKind::Ros2 => {
                return Err(FieldError::new(field("ros2"), "is only used with kind = \"ros2\""));
            }
            (Some(r), _) => self.ros2(&field("ros2"), r, joints)?,
            _ => {}
        }
        Ok(PlantSetup {
            kind: p.kind,
            state_timeout_ns: (timeout * 1e9).round() as i64,
            command_limit_n: limit,
            lead_ns: (lead * 1e9).round() as i64,
        })
    }

    fn ros2(&self, field: &str, r: &Ros2Spec, joints: usize) -> Result<(), FieldError> {
        for (name, topic) in [("state_topic", &r.state_topic), ("command_topic", &r.command_topic)] {
            let ok = topic.starts_with('/')
                && topic.len() > 1
                && !topic.ends_with('/')
                && topic[1..].split('/').all(|c| {
                    !c.is_empty()
                        && c.chars().all(|ch| ch.is_ascii_alphanumeric() || ch == '_')
                        && !c.starts_with(|ch: char| ch.is_ascii_digit())
                });
            if !ok {
                return Err(FieldError::new(
                    format!("{field}.{name}"),
                    format!("`{topic}` is not an absolute ROS 2 topic name (/name/of/topic: letters, digits, '_')"),
                ));
            }
        }
        match (&r.joint, r.joints.len()) {
            (Some(_), n) if n > 0 => {
                return Err(FieldError::new(format!("{field}.joint"), "give `joint` or `joints`, not both"));
            }
            (Some(_), _) if joints > 1 => {
                let why = format!("names one joint; the scenario has joints = {joints}: name them in `joints = [...]`");
                return Err(FieldError::new(format!("{field}.joint"), why));
            }
            (_, n) if n > 0 && n != joints => {
                let why = format!("names {n} joints; the scenario has joints = {joints}");
                return Err(FieldError::new(format!("{field}.joints"), why));
            }
            _ => {}
        }
        let names = r.joint.iter().chain(&r.joints);
        for (k, name) in names.clone().enumerate() {
            let at = if r.joint.is_some() { "joint".to_string() } else { format!("joints[{k}]") };
            if name.is_empty() {
                return Err(FieldError::new(format!("{field}.{at}"), "must name a joint"));
            }
            if names.clone().take(k).any(|n| n == name) {
                return Err(FieldError::new(format!("{field}.{at}"), format!("`{name}` is named twice")));
            }
        }
        if r.distro != "jazzy" {
            return Err(FieldError::new(
                format!("{field}.distro"),
                format!("`{}`: only \"jazzy\" (rmw_zenoh's Jazzy key and token layout) is implemented", r.distro),
            ));
        }
        if r.domain_id > 232 {
            return Err(FieldError::new(format!("{field}.domain_id"), format!("must be 0..=232, got {}", r.domain_id)));
        }
        Ok(())
    }

    pub(super) fn trace(&self, field: &str, file: &Path) -> Result<PiecewiseLinear, FieldError> {
        let path = self.base.join(file);
        PiecewiseLinear::from_csv_path(&path).map_err(|e| FieldError::new(field, format!("{}: {e}", path.display())))
    }

    pub(super) fn signal(&self, field: &str, s: &SignalSpec) -> Result<Signal, FieldError> {
        Ok(match s {
            SignalSpec::Zero => Signal::Zero,
            SignalSpec::Sine { amplitude, omega_rad_s, phase_rad, offset } => Signal::Sine {
                amplitude: self.finite(&format!("{field}.amplitude"), *amplitude)?,
                omega_rad_s: self.finite(&format!("{field}.omega_rad_s"), *omega_rad_s)?,
                phase_rad: self.finite(&format!("{field}.phase_rad"), *phase_rad)?,
                offset: self.finite(&format!("{field}.offset"), *offset)?,
            },
            SignalSpec::Trace { file } => Signal::Trace(self.trace(&format!("{field}.file"), file)?),
            SignalSpec::Points { points } => {
                let points: Vec<(f64, f64)> = points.iter().map(|&[t, v]| (t, v)).collect();
                let pwl = PiecewiseLinear::new(&points)
                    .map_err(|e| FieldError::new(format!("{field}.points"), e.to_string()))?;
                Signal::Trace(pwl)
            }
            SignalSpec::Press { approach_n, press_at_s, press_n, hold_s, release_n, release_hold_s, ramp_s } => {
                let f = |name: &str, v: f64| self.finite(&format!("{field}.{name}"), v);
                let (approach, press, release) =
                    (f("approach_n", *approach_n)?, f("press_n", *press_n)?, f("release_n", *release_n)?);
                let ramp = self.positive(&format!("{field}.ramp_s"), *ramp_s)?;
                let at = f("press_at_s", *press_at_s)?;
                if at < ramp {
                    return Err(FieldError::new(
                        format!("{field}.press_at_s"),
                        format!("must be at least ramp_s ({ramp}), got {at}"),
                    ));
                }
                let hold = self.positive(&format!("{field}.hold_s"), *hold_s)?;
                let release_hold = self.positive(&format!("{field}.release_hold_s"), *release_hold_s)?;
                let mut t = at + ramp + hold;
                let mut points = vec![(0.0, 0.0), (ramp, approach), (at, approach), (at + ramp, press), (t, press)];
                t += ramp;
                points.push((t, release));
                t += release_hold;
                points.push((t, release));
                points.push((t + ramp, 0.0));
                Signal::Trace(PiecewiseLinear::new(&points).map_err(|e| FieldError::new(field, e.to_string()))?)
            }
            SignalSpec::Chirp { amplitude, f0_hz, f1_hz, sweep_s, start_s, offset } => {
                let f = |name: &str, v: f64| self.finite(&format!("{field}.{name}"), v);
                let (f0, f1) = (
                    self.positive(&format!("{field}.f0_hz"), *f0_hz)?,
                    self.positive(&format!("{field}.f1_hz"), *f1_hz)?,
                );
                Signal::Chirp(crate::signal::Chirp {
                    amplitude: f("amplitude", *amplitude)?,
                    f0_hz: f0,
                    f1_hz: f1,
                    start_s: f("start_s", *start_s)?,
                    sweep_s: self.positive(&format!("{field}.sweep_s"), *sweep_s)?,
                    offset: f("offset", *offset)?,
                })
            }
            SignalSpec::External if field == "operator.force" => Signal::External,
            SignalSpec::External => return Err(FieldError::new(field, "only operator.force can be external")),
        })
    }

    /// Under arrival, `t - T(t) = s` has one solution and keeps samples in order only
    /// while `T'(t) < 1`.
    pub(super) fn order_preserving(
        &self,
        field: &str,
        d: &DelaySpec,
        profile: &DelayProfile,
        convention: DelayConvention,
    ) -> Result<(), FieldError> {
        let (_, rise) = profile.slope_bounds();
        if convention != DelayConvention::Arrival || rise < 1.0 {
            return Ok(());
        }
        let why = "under convention = \"arrival\" the delay may not grow as fast as time (T' < 1), or later \
                   samples would overtake earlier ones; lower it or use convention = \"departure\"";
        Err(match d {
            DelaySpec::Trace { .. } => {
                FieldError::new(format!("{field}.file"), format!("a segment rises with slope {rise}: {why}"))
            }
            DelaySpec::Step { before_s, after_s, ramp_s, .. } => FieldError::new(
                format!("{field}.ramp_s"),
                format!("a rise of {} s over ramp_s = {ramp_s} s: {why}", after_s - before_s),
            ),
            DelaySpec::Spikes { height_s, rise_s, .. } => FieldError::new(
                format!("{field}.rise_s"),
                format!("a rise of height_s = {height_s} s over rise_s = {rise_s} s: {why}"),
            ),
            _ => FieldError::new(field, format!("amplitude_s * omega_rad_s = {rise}: {why}")),
        })
    }

    /// The points of a step or spikes profile (a rise or fall of no duration takes a
    /// nanosecond).
    fn delay_points(&self, field: &str, d: &DelaySpec) -> Result<PiecewiseLinear, FieldError> {
        let f = |name: &str, v: f64| self.finite(&format!("{field}.{name}"), v);
        let not_negative = |name: &str, v: f64| {
            if f(name, v)? < 0.0 {
                return Err(FieldError::new(format!("{field}.{name}"), format!("must not be negative, got {v}")));
            }
            Ok(v)
        };
        let at_least_a_ns = |v: f64| v.max(1e-9);
        let points = match *d {
            DelaySpec::Step { before_s, after_s, at_s, ramp_s, .. } => {
                let (before, after, at) =
                    (f("before_s", before_s)?, f("after_s", after_s)?, not_negative("at_s", at_s)?);
                let ramp = at_least_a_ns(not_negative("ramp_s", ramp_s)?);
                vec![(0.0, before), (at.max(1e-9), before), (at.max(1e-9) + ramp, after)]
            }
            DelaySpec::Spikes { base_s, height_s, first_s, every_s, count, rise_s, hold_s, fall_s, .. } => {
                let (base, height) = (f("base_s", base_s)?, f("height_s", height_s)?);
                let first = not_negative("first_s", first_s)?.max(1e-9);
                let (rise, hold, fall) = (
                    at_least_a_ns(not_negative("rise_s", rise_s)?),
                    not_negative("hold_s", hold_s)?,
                    at_least_a_ns(not_negative("fall_s", fall_s)?),
                );
                let every = f("every_s", every_s)?;
                if count > 1 && every <= rise + hold + fall {
                    let why = format!(
                        "must be longer than a spike (rise_s + hold_s + fall_s = {}), got {every}",
                        rise + hold + fall
                    );
                    return Err(FieldError::new(format!("{field}.every_s"), why));
                }
                let mut points = vec![(0.0, base)];
                for i in 0..count {
                    let t = first + f64::from(i) * every;
                    points.extend([(t, base), (t + rise, base + height)]);
                    if hold > 0.0 {
                        points.push((t + rise + hold, base + height));
                    }
                    points.push((t + rise + hold + fall, base));
                }
                points
            }
            _ => unreachable!("only a step or spikes profile has points"),
        };
        PiecewiseLinear::new(&points).map_err(|e| FieldError::new(field, e.to_string()))
    }

    /// A profile as written; `convention` is that of the channel it drives (`None` for an
    /// estimate, read at the side's own time).
    pub(super) fn delay(
        &self,
        field: &str,
        d: &DelaySpec,
        bound_s: f64,
        convention: Option<DelayConvention>,
    ) -> Result<DelayProfile, FieldError> {
        let jitter_of = |j: &Option<JitterSpec>| -> Result<Option<Jitter>, FieldError> {
            match j {
                None => Ok(None),
                Some(j) => {
                    let f = format!("{field}.jitter.bound_s");
                    if self.finite(&f, j.bound_s)? < 0.0 {
                        return Err(FieldError::new(&f, format!("must not be negative, got {}", j.bound_s)));
                    }
                    Ok(Some(Jitter { bound_s: j.bound_s, seed: j.seed }))
                }
            }
        };
        let profile = match d {
            DelaySpec::Constant { delay_s, jitter } => DelayProfile {
                shape: DelayShape::Constant { delay_s: self.finite(&format!("{field}.delay_s"), *delay_s)? },
                jitter: jitter_of(jitter)?,
            },
            DelaySpec::Sine { mean_s, amplitude_s, omega_rad_s, phase_rad, jitter } => DelayProfile {
                shape: DelayShape::Sine {
                    mean_s: self.finite(&format!("{field}.mean_s"), *mean_s)?,
                    amplitude_s: self.finite(&format!("{field}.amplitude_s"), *amplitude_s)?,
                    omega_rad_s: self.finite(&format!("{field}.omega_rad_s"), *omega_rad_s)?,
                    phase_rad: self.finite(&format!("{field}.phase_rad"), *phase_rad)?,
                },
                jitter: jitter_of(jitter)?,
            },
            DelaySpec::Trace { file, jitter } => DelayProfile {
                shape: DelayShape::Trace(self.trace(&format!("{field}.file"), file)?),
                jitter: jitter_of(jitter)?,
            },
            DelaySpec::Step { jitter, .. } | DelaySpec::Spikes { jitter, .. } => {
                DelayProfile { shape: DelayShape::Trace(self.delay_points(field, d)?), jitter: jitter_of(jitter)? }
            }
        };
        if let Some(convention) = convention {
            self.order_preserving(field, d, &profile, convention)?;
        }
        let (lo, hi) = profile.bounds_s();
        if lo < 0.0 {
            return Err(FieldError::new(
                field,
                format!("the delay goes negative (down to {lo} s); a delay must be >= 0"),
            ));
        }
        if hi > bound_s {
            return Err(FieldError::new(
                field,
                format!("the delay reaches {hi} s, above the bound delay.bound_s = {bound_s} s"),
            ));
        }
        Ok(profile)
    }
}

/// Rejects a closed-loop model with an eigenvalue in the closed right half-plane.
pub(super) fn check_stable<const N: usize>(
    field: &str,
    what: &str,
    a: &nalgebra::SMatrix<f64, N, N>,
) -> Result<(), FieldError> {
    let dynamic = nalgebra::DMatrix::from_iterator(N, N, a.iter().copied());
    for ev in dynamic.complex_eigenvalues().iter() {
        if ev.re >= 0.0 || ev.re.is_nan() {
            return Err(FieldError::new(
                field,
                format!("the {what} is not stable: eigenvalue {:.4}{:+.4}i", ev.re, ev.im),
            ));
        }
    }
    Ok(())
}

/// FNV-1a over a sequence of byte slices: stable across builds and machines.
pub fn fnv1a<'a>(parts: impl IntoIterator<Item = &'a [u8]>) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for part in parts {
        for &b in part {
            h ^= b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

/// The fields on which two parameter lists differ, as `field (ours X, theirs Y)`.
pub fn differing_fields(ours: &[(String, String)], theirs: &[(String, String)]) -> Vec<String> {
    let find = |list: &[(String, String)], k: &str| list.iter().find(|(f, _)| f == k).map(|(_, v)| v.clone());
    let mut keys: Vec<&String> = ours.iter().chain(theirs).map(|(k, _)| k).collect();
    keys.sort();
    keys.dedup();
    keys.into_iter()
        .filter_map(|k| {
            let (a, b) = (find(ours, k), find(theirs, k));
            (a != b).then(|| format!("{k} (ours {}, theirs {})", a.unwrap_or("-".into()), b.unwrap_or("-".into())))
        })
        .collect()
}
