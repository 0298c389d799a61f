//! The experiments of `teleop compare --suite field` (docs/model.md, "The field
//! experiments"): what each changes of the scenario file (the slave's environment, the
//! operator's force, the initial positions and the duration), applied before a channel
//! condition. The controllers' and predictors' parameters stay the file's.

use super::bode::{self, BodeCurve, Stroke};
use anyhow::anyhow;
use common::analysis::transparency::{
    impedance, transparency as errors, ImpedanceEstimate, Transparency, DEFAULT_SEGMENT,
};
use common::output::{ImpedanceKind, TransparencyRow};
use common::sim::JointRun;
use std::path::Path;

/// The suites `--suite` names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Suite {
    /// Free motion, the paper's friction, a stiff wall, soft tissue and a chirp against
    /// a spring, each under the field conditions.
    Field,
}

/// One experiment: a name and the scenario keys it sets.
#[derive(Debug, Clone, PartialEq)]
pub struct Experiment {
    /// Its name in compare.csv and in the cells' file names.
    pub name: String,
    /// Top-level keys and sections merged into the scenario file (a section's keys
    /// replace the file's keys of that name, the others stay).
    pub table: toml::Table,
    /// When the operator stops pressing (the contact metrics' end).
    pub release_s: Option<f64>,
    /// The transparency is estimated from this experiment's runs.
    pub chirp: bool,
    /// Its traces under the nominal condition are drawn (contact.csv, contact.svg).
    pub contact_figure: bool,
}

/// The wall's and the tissue's surface (rad), where the slave meets them from rest at 0.
pub const SURFACE_RAD: f64 = 0.05;
/// How long every experiment runs but the chirp (s).
pub const DURATION_S: f64 = 16.0;
/// How long the chirp experiment runs (s): a sweep from 0.1 Hz to 8 Hz over 40 s from
/// 1 s, beyond the band at both ends.
pub const CHIRP_DURATION_S: f64 = 42.0;
/// The band the transparency is measured over (Hz): from the estimate's second bin.
pub const BAND_HZ: (f64, f64) = (0.25, 4.0);

/// The press of the contact experiments: 0.6 N of approach, 3 N from 3 s held 6 s, a
/// 1 N pull back from 10 s; the operator stops pressing at 9.5 s.
const PRESS: &str = "{ kind = \"press\", approach_n = 0.6, press_at_s = 3.0, press_n = 3.0, hold_s = 6.0, \
                     release_n = -1.0 }";
const RELEASE_S: f64 = 9.5;

/// The `[environment]` keys an experiment's environment of another kind keeps: the
/// predictors' friction model and the disturbance.
const MODEL_KEYS: [&str; 4] = ["sigma1", "delta", "fn", "disturbance"];

impl Experiment {
    fn new(name: &str, text: &str, release_s: Option<f64>, chirp: bool) -> Self {
        let table = toml::from_str(text).expect("a literal table");
        Self { name: name.into(), table, release_s, chirp, contact_figure: name == "wall" }
    }

    /// A field experiment: `text` and wave variables with their time-varying delay
    /// correction, as the literature compares them.
    fn field_one(name: &str, text: &str, release_s: Option<f64>, chirp: bool) -> Self {
        Self::new(name, &format!("{text}[schemes.wave]\ndelay_correction = true\n"), release_s, chirp)
    }

    /// The experiment that changes nothing: `teleop compare` without a suite.
    pub fn scenario() -> Self {
        Self::new("scenario", "", None, false)
    }

    /// The field suite: `free` (no contact, the file's operator), `friction` (the file
    /// as it is, the paper's environment), `wall` (a wall at 0.05 rad, `k = 1000 N m/rad`,
    /// `b = 1 N m s/rad`, pressed), `tissue` (Hunt-Crossley at 0.05 rad, `k = 200`,
    /// `lambda = 5`, `n = 1.5`, pressed) and `chirp` (a spring `k = 5`, `b = 0.5` at 0
    /// driven by a 2 N chirp from 0.1 to 8 Hz over 40 s). The contact and chirp experiments start
    /// both sides at rest at 0. Every experiment runs [`DURATION_S`] but the chirp,
    /// [`CHIRP_DURATION_S`]. Wave variables run with their delay correction.
    pub fn field() -> Vec<Experiment> {
        let at_rest = "[master]\nx0 = 0.0\nv0 = 0.0\n[slave]\nx0 = 0.0\nv0 = 0.0\n";
        let timed = |d: f64| format!("duration_s = {d:?}\n");
        vec![
            Self::field_one("free", &format!("{}[environment]\nkind = \"free\"\n", timed(DURATION_S)), None, false),
            Self::field_one("friction", &timed(DURATION_S), None, false),
            Self::field_one(
                "wall",
                &format!(
                    "{}{at_rest}[operator]\nforce = {PRESS}\n[environment]\nkind = \"wall\"\nposition = {SURFACE_RAD:?}\nk = 1000.0\nb = 1.0\n",
                    timed(DURATION_S)
                ),
                Some(RELEASE_S),
                false,
            ),
            Self::field_one(
                "tissue",
                &format!(
                    "{}{at_rest}[operator]\nforce = {PRESS}\n[environment]\nkind = \"hunt-crossley\"\nposition = {SURFACE_RAD:?}\nk = 200.0\nlambda = 5.0\nn = 1.5\n",
                    timed(DURATION_S)
                ),
                Some(RELEASE_S),
                false,
            ),
            Self::field_one(
                "chirp",
                &format!(
                    "{}{at_rest}[operator]\nforce = {{ kind = \"chirp\", amplitude = 2.0, f0_hz = 0.1, f1_hz = 8.0, sweep_s = 40.0, start_s = 1.0 }}\n[environment]\nkind = \"spring\"\nposition = 0.0\nk = 5.0\nb = 0.5\n",
                    timed(CHIRP_DURATION_S)
                ),
                None,
                true,
            ),
        ]
    }

    /// `base` with this experiment's keys merged in. An `[environment]` of another kind
    /// keeps only the file's friction (the predictors' model) and disturbance.
    pub fn apply(&self, base: &toml::Table) -> anyhow::Result<toml::Table> {
        let mut t = base.clone();
        for (key, value) in &self.table {
            match (value, t.get_mut(key)) {
                (toml::Value::Table(keys), Some(toml::Value::Table(section))) => {
                    if key == "environment" && keys.contains_key("kind") {
                        section.retain(|k, _| MODEL_KEYS.contains(&k));
                    }
                    merge(section, keys);
                }
                (_, Some(toml::Value::Table(_))) => return Err(anyhow!("`{key}` is a section of the scenario file")),
                _ => drop(t.insert(key.clone(), value.clone())),
            }
        }
        // Several joints: every joint in the experiment's environment and at rest where
        // it starts; the file's other per-joint keys stay.
        if let Some(toml::Value::Table(joints)) = t.get_mut("joint") {
            for joint in joints.iter_mut().filter_map(|(_, v)| v.as_table_mut()) {
                for (section, keys) in self.table.iter().filter_map(|(k, v)| Some((k, v.as_table()?))) {
                    let replaced = section == "environment" && keys.contains_key("kind");
                    if let Some(toml::Value::Table(own)) = joint.get_mut(section) {
                        own.retain(|k, _| !keys.contains_key(k) && (!replaced || MODEL_KEYS.contains(&k)));
                    }
                }
            }
        }
        Ok(t)
    }
}

/// The transparency of one joint's run: the impedance the operator feels (the force the
/// master displays over `vm`) against the environment's (`Fe` over `vs`) over
/// [`BAND_HZ`], and the two estimates.
pub fn transparency(
    run: &JointRun,
    step_ns: i64,
) -> anyhow::Result<(Transparency, ImpedanceEstimate, ImpedanceEstimate)> {
    let column = |f: fn(&common::sim::Row) -> f64| -> Vec<f64> { run.rows.iter().map(f).collect() };
    let h = step_ns as f64 * 1e-9;
    let zt = impedance(&column(|r| r.master.port.f), &column(|r| r.master.v), h, DEFAULT_SEGMENT)?;
    let ze = impedance(&column(|r| r.slave.force), &column(|r| r.slave.v), h, DEFAULT_SEGMENT)?;
    Ok((errors(&zt, &ze, BAND_HZ)?, zt, ze))
}

/// bode.svg from transparency.csv's rows: every scheme's `Zt` solid and the first
/// scheme's `Ze` dashed (the environment is the same in every run).
pub fn write_bode(path: &Path, rows: &[TransparencyRow]) -> anyhow::Result<()> {
    let schemes = super::first_seen(rows.iter().map(|r| r.scheme.as_str()));
    fn of<'a>(
        rows: &'a [TransparencyRow],
        scheme: &'a str,
        which: ImpedanceKind,
    ) -> impl Iterator<Item = &'a TransparencyRow> {
        rows.iter().filter(move |r| r.scheme == scheme && r.which == which)
    }
    let mut curves: Vec<BodeCurve> = schemes
        .iter()
        .map(|s| BodeCurve::of_rows(&format!("Zt {s}"), Stroke::Solid, of(rows, s, ImpedanceKind::Zt)))
        .collect();
    if let Some(first) = schemes.first() {
        curves.push(BodeCurve::of_rows("Ze environment", Stroke::Dashed, of(rows, first, ImpedanceKind::Ze)));
    }
    let title = rows.first().map(|r| format!("felt impedance Zt against Ze: {} under {}", r.experiment, r.condition));
    bode::write(path, &title.unwrap_or_default(), &curves)
}

/// `from`'s keys into `to`, table into table, any other value replaced; a table with a
/// `kind` (a signal, a profile) is one value and replaces the one it meets.
fn merge(to: &mut toml::Table, from: &toml::Table) {
    for (key, value) in from {
        match (value, to.get_mut(key)) {
            (toml::Value::Table(inner), Some(toml::Value::Table(own))) if !inner.contains_key("kind") => {
                merge(own, inner)
            }
            _ => drop(to.insert(key.clone(), value.clone())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_experiment_replaces_the_environment_but_keeps_the_model_s_friction() {
        let base: toml::Table = toml::from_str(
            "duration_s = 20.0\n[schemes.wave]\nb = 2.0\n[operator]\nforce = { kind = \"sine\", amplitude = 1.0 }\n[environment]\nsigma1 = 0.3\n[slave]\nKs = 5.0\n[joint.2.environment]\nfn = 0.2\nk = 3.0\n[joint.2.master]\nx0 = 0.4\nKm = 3.0\n",
        )
        .unwrap();
        let wall = Experiment::field().into_iter().find(|e| e.name == "wall").unwrap();
        let t = wall.apply(&base).unwrap();
        assert_eq!(t["duration_s"].as_float(), Some(16.0));
        assert_eq!(t["environment"]["kind"].as_str(), Some("wall"));
        assert_eq!(t["environment"]["sigma1"].as_float(), Some(0.3));
        assert_eq!(t["slave"]["Ks"].as_float(), Some(5.0));
        assert_eq!(t["slave"]["x0"].as_float(), Some(0.0));
        assert_eq!(t["schemes"]["wave"]["b"].as_float(), Some(2.0));
        // A signal is replaced whole.
        assert_eq!(t["operator"]["force"].get("amplitude"), None);
        assert_eq!(t["operator"]["force"]["kind"].as_str(), Some("press"));
        assert_eq!(t["schemes"]["wave"]["delay_correction"].as_bool(), Some(true));
        // Joint 2 keeps its friction model and its own gains, not its start or contact keys.
        assert_eq!(t["joint"]["2"]["environment"].as_table().unwrap().keys().collect::<Vec<_>>(), ["fn"]);
        assert_eq!(t["joint"]["2"]["master"].as_table().unwrap().keys().collect::<Vec<_>>(), ["Km"]);
        assert_eq!(Experiment::scenario().apply(&base).unwrap(), base);
    }

    /// A run with no delay and a near-ideal coupling (the slave a stiff PD on the
    /// master's position with the environment force cancelled, `kf = 0`, and a master
    /// stiff enough to hold against the spring it displays): the felt impedance is the
    /// environment's within 0.5 dB and 6 degrees over the band (the phase lag of the
    /// loop's two one-step transports, `2 w h` = 2.9 degrees at 4 Hz, and of the PD, 1.2
    /// degrees there); the paper's slave, which
    /// follows the master with a gain of `Kw / Ks = 1/8`, is far from it.
    #[test]
    fn no_delay_and_an_ideal_coupling_is_transparent() {
        use common::scenario::Scenario;
        use common::scheme::Scheme;
        use common::sim::{simulate_scheme, simulate_targets};
        let chirp = Experiment::field().into_iter().find(|e| e.chirp).unwrap();
        let run = |slave: &str| {
            let base: toml::Table = toml::from_str(&format!(
                "[delay]\nm2s = {{ kind = \"constant\", delay_s = 0.0 }}\ns2m = {{ kind = \"constant\", delay_s = 0.0 }}\n{slave}"
            ))
            .unwrap();
            let text = toml::to_string(&chirp.apply(&base).unwrap()).unwrap();
            let s = Scenario::from_toml(&text, "t.toml", Path::new("."), "t").unwrap();
            let r = simulate_scheme(&s, Scheme::NO_PREDICTION, &simulate_targets(&s));
            transparency(&r.joints[0], s.step_ns).unwrap().0
        };
        // The paper's master takes `+beta Fe` (section 2): against a spring it needs a
        // stiffness above the spring's to stay put.
        let ideal =
            run("[master]\nKm = 20.0\nBm = 2.0\n[slave]\nkf = 0.0\nBs = 40.0\nBw = 40.0\nKs = 400.0\nKw = 400.0\n");
        assert!(ideal.bins >= 20, "{ideal:?}");
        assert!(ideal.rms_magnitude_db.abs() < 0.5 && ideal.max_magnitude_db.abs() < 0.5, "{ideal:?}");
        assert!(ideal.rms_phase_deg.abs() < 6.0 && ideal.max_phase_deg.abs() < 6.0, "{ideal:?}");
        let paper = run("");
        assert!(paper.rms_magnitude_db > 6.0, "{paper:?}");
    }
}
