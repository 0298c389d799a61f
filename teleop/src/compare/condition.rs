//! The channel conditions of `teleop compare`: the default six, a conditions file, and
//! how a condition turns a scenario file into the cell's scenario (a TOML table that
//! `teleop sim` reads as it is).

use anyhow::{anyhow, Context};
use common::scenario::LossSpec;
use serde::Deserialize;
use std::path::Path;

fn one() -> f64 {
    1.0
}

/// One channel condition, applied to both directions.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Condition {
    /// Its name in compare.csv, compare.md and the cell's file name.
    pub name: String,
    /// Every delay profile (and `delay.bound_s`) times this.
    #[serde(default = "one")]
    pub delay_scale: f64,
    /// Uniform jitter (s) added to each profile's (seed 0 where it had none).
    #[serde(default)]
    pub jitter_s: f64,
    /// The loss model of both directions (`[channel] loss_*`).
    #[serde(default)]
    pub loss: LossSpec,
    /// A blackout of both directions, `[from_s, to_s]`.
    #[serde(default)]
    pub blackout_s: Option<[f64; 2]>,
    /// A delay profile (a `[delay] m2s` table) for both directions instead of the
    /// scenario's, before `delay_scale` and `jitter_s` apply.
    #[serde(default)]
    pub delay: Option<toml::Table>,
}

/// A conditions file: `[[condition]]` tables.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ConditionsFile {
    condition: Vec<Condition>,
}

impl Condition {
    fn named(name: &str) -> Self {
        Self { name: name.into(), delay_scale: 1.0, jitter_s: 0.0, loss: LossSpec::None, blackout_s: None, delay: None }
    }

    /// The default conditions for a run of `duration_s`: the scenario's delays; twice
    /// those; 20 ms of jitter; 5 % Bernoulli loss; Gilbert-Elliott bursts (good to bad
    /// 1 %, bad to good 10 % per sample: bursts of 10 samples on average, 9.1 % lost);
    /// a 1.5 s blackout of both directions centred in the run.
    pub fn defaults(duration_s: f64) -> Vec<Condition> {
        let mid = duration_s / 2.0;
        vec![
            Condition::named("nominal"),
            Condition { delay_scale: 2.0, ..Condition::named("delay-x2") },
            Condition { jitter_s: 0.02, ..Condition::named("jitter-20ms") },
            Condition { loss: LossSpec::Bernoulli { p: 0.05 }, ..Condition::named("loss-5%") },
            Condition {
                loss: LossSpec::GilbertElliott { p_gb: 0.01, p_bg: 0.1, loss_good: 0.0, loss_bad: 1.0 },
                ..Condition::named("bursts")
            },
            Condition { blackout_s: Some([mid - 0.75, mid + 0.75]), ..Condition::named("blackout-1.5s") },
        ]
    }

    /// The field suite's conditions for a run of `duration_s`: the defaults, a delay step
    /// of both directions from 0.2 s to 0.6 s at 8 s (over 0.5 s, as fast as the arrival
    /// reading allows with margin), and delay spikes: from 0.2 s, three spikes of 0.4 s
    /// (rising over 0.5 s, held 0.2 s, falling at once) every 4 s from 3 s.
    pub fn field(duration_s: f64) -> Vec<Condition> {
        let table = |text: &str| toml::from_str::<toml::Table>(text).expect("a literal table");
        let mut all = Self::defaults(duration_s);
        all.push(Condition {
            delay: Some(table("kind = \"step\"\nbefore_s = 0.2\nafter_s = 0.6\nat_s = 8.0\nramp_s = 0.5\n")),
            ..Condition::named("delay-step")
        });
        all.push(Condition {
            delay: Some(table(
                "kind = \"spikes\"\nbase_s = 0.2\nheight_s = 0.4\nfirst_s = 3.0\nevery_s = 4.0\ncount = 3\nrise_s = 0.5\nhold_s = 0.2\nfall_s = 0.0\n",
            )),
            ..Condition::named("spikes")
        });
        all
    }

    /// Reads a conditions file; names must be unique and usable as file names.
    pub fn load(path: &Path) -> anyhow::Result<Vec<Condition>> {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
        let file: ConditionsFile =
            toml::from_str(&text).map_err(|e| anyhow!("{}: {}", path.display(), e.message().replace('\n', " ")))?;
        let mut seen = std::collections::BTreeSet::new();
        for c in &file.condition {
            let bad = |why: String| anyhow!("{}: condition `{}`: {why}", path.display(), c.name);
            if c.name.is_empty() || !c.name.chars().all(|ch| ch.is_ascii_alphanumeric() || "-_.%+".contains(ch)) {
                return Err(bad("a name is letters, digits and - _ . % +".into()));
            }
            if !seen.insert(c.name.clone()) {
                return Err(bad("named twice".into()));
            }
            if !(c.delay_scale.is_finite() && c.delay_scale >= 0.0) {
                return Err(bad(format!("delay_scale must be a finite number, not negative, got {}", c.delay_scale)));
            }
            if !(c.jitter_s.is_finite() && c.jitter_s >= 0.0) {
                return Err(bad(format!("jitter_s must be a finite number, not negative, got {}", c.jitter_s)));
            }
        }
        if file.condition.is_empty() {
            return Err(anyhow!("{}: no [[condition]]", path.display()));
        }
        Ok(file.condition)
    }

    /// The cell's scenario: the file's table `base` (with its trace paths made absolute
    /// from `folder`) and this condition applied. The scenario's own `[channel]`
    /// settings are replaced where the condition sets them.
    pub fn apply(&self, base: &toml::Table, folder: &Path) -> anyhow::Result<toml::Table> {
        let mut t = base.clone();
        absolute_traces(&mut t, folder);
        let delay = table(&mut t, "delay");
        for key in ["m2s", "s2m"] {
            if let Some(profile) = &self.delay {
                delay.insert(key.into(), toml::Value::Table(profile.clone()));
            }
            let profile = delay.entry(key).or_insert_with(|| toml::Value::Table(paper_delay()));
            let profile = profile.as_table_mut().ok_or_else(|| anyhow!("delay.{key} is not a table"))?;
            if self.delay_scale != 1.0 {
                scale(profile, self.delay_scale).map_err(|e| anyhow!("delay.{key}: {e}"))?;
            }
            if self.jitter_s > 0.0 {
                let jitter = table(profile, "jitter");
                let bound = jitter.get("bound_s").and_then(toml::Value::as_float).unwrap_or(0.0);
                jitter.insert("bound_s".into(), (bound + self.jitter_s).into());
                jitter.entry("seed").or_insert(0.into());
            }
        }
        if self.delay_scale != 1.0 {
            let bound = delay.get("bound_s").and_then(toml::Value::as_float).unwrap_or(1.0);
            delay.insert("bound_s".into(), (bound * self.delay_scale).into());
            if let Some(p) = delay.get_mut("estimate_profile").and_then(toml::Value::as_table_mut) {
                scale(p, self.delay_scale).map_err(|e| anyhow!("delay.estimate_profile: {e}"))?;
            }
        }
        let channel = table(&mut t, "channel");
        if self.loss != LossSpec::None {
            let loss = loss_table(&self.loss);
            channel.insert("loss_m2s".into(), loss.clone().into());
            channel.insert("loss_s2m".into(), loss.into());
        }
        if let Some([a, b]) = self.blackout_s {
            let windows = toml::Value::Array(vec![toml::Value::Array(vec![a.into(), b.into()])]);
            channel.insert("blackout_m2s".into(), windows.clone());
            channel.insert("blackout_s2m".into(), windows);
        }
        Ok(t)
    }
}

/// The default profile of `[delay] m2s`/`s2m` (common::scenario's), for a file that
/// leaves it out.
fn paper_delay() -> toml::Table {
    toml::from_str("kind = \"sine\"\nmean_s = 0.4\namplitude_s = 0.2\n").expect("a literal table")
}

fn loss_table(loss: &LossSpec) -> toml::Table {
    let mut t = toml::Table::new();
    let mut set = |k: &str, v: toml::Value| drop(t.insert(k.into(), v));
    match *loss {
        LossSpec::None => set("kind", "none".into()),
        LossSpec::Bernoulli { p } => {
            set("kind", "bernoulli".into());
            set("p", p.into());
        }
        LossSpec::GilbertElliott { p_gb, p_bg, loss_good, loss_bad } => {
            set("kind", "gilbert-elliott".into());
            set("p_gb", p_gb.into());
            set("p_bg", p_bg.into());
            set("loss_good", loss_good.into());
            set("loss_bad", loss_bad.into());
        }
    }
    t
}

/// The sub-table `key` of `t`, made if missing.
fn table<'a>(t: &'a mut toml::Table, key: &str) -> &'a mut toml::Table {
    let v = t.entry(key).or_insert_with(|| toml::Value::Table(toml::Table::new()));
    if !v.is_table() {
        *v = toml::Value::Table(toml::Table::new());
    }
    v.as_table_mut().expect("made a table above")
}

/// Scales a constant or sine delay profile's delays.
fn scale(profile: &mut toml::Table, k: f64) -> Result<(), String> {
    let kind = profile.get("kind").and_then(toml::Value::as_str).unwrap_or("");
    let keys: &[&str] = match kind {
        "constant" => &["delay_s"],
        "sine" => &["mean_s", "amplitude_s"],
        "step" => &["before_s", "after_s", "ramp_s"],
        "spikes" => &["base_s", "height_s", "rise_s"],
        other => return Err(format!("a `{other}` profile cannot be scaled (constant, sine, step or spikes only)")),
    };
    for key in keys {
        let v = profile.get(*key).and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)));
        profile.insert((*key).into(), (v.unwrap_or(0.0) * k).into());
    }
    Ok(())
}

/// Every `file = "..."` of a `kind = "trace"` table, made absolute from `folder`.
fn absolute_traces(t: &mut toml::Table, folder: &Path) {
    let is_trace = t.get("kind").and_then(toml::Value::as_str) == Some("trace");
    for (key, v) in t.iter_mut() {
        match v {
            toml::Value::Table(inner) => absolute_traces(inner, folder),
            toml::Value::String(s) if is_trace && key == "file" && Path::new(s.as_str()).is_relative() => {
                let abs = std::path::absolute(folder.join(s.as_str())).unwrap_or_else(|_| folder.join(s.as_str()));
                *s = abs.display().to_string();
            }
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_condition_rewrites_the_delay_and_the_channel() {
        let base: toml::Table =
            toml::from_str("[delay]\nbound_s = 1.0\nm2s = { kind = \"constant\", delay_s = 0.1 }\n").unwrap();
        let c = Condition {
            delay_scale: 2.0,
            jitter_s: 0.02,
            loss: LossSpec::Bernoulli { p: 0.05 },
            blackout_s: Some([4.0, 5.5]),
            ..Condition::named("x")
        };
        let t = c.apply(&base, Path::new(".")).unwrap();
        let d = t["delay"].as_table().unwrap();
        assert_eq!(d["bound_s"].as_float(), Some(2.0));
        assert_eq!(d["m2s"]["delay_s"].as_float(), Some(0.2));
        assert_eq!(d["m2s"]["jitter"]["bound_s"].as_float(), Some(0.02));
        // The default profile, written out and doubled.
        assert_eq!(d["s2m"]["mean_s"].as_float(), Some(0.8));
        assert_eq!(d["s2m"]["amplitude_s"].as_float(), Some(0.4));
        assert_eq!(t["channel"]["loss_s2m"]["p"].as_float(), Some(0.05));
        assert_eq!(t["channel"]["blackout_m2s"][0][1].as_float(), Some(5.5));
    }

    #[test]
    fn a_trace_delay_is_not_scaled() {
        let base: toml::Table = toml::from_str("[delay]\nm2s = { kind = \"trace\", file = \"d.csv\" }\n").unwrap();
        let c = Condition { delay_scale: 2.0, ..Condition::named("x") };
        let e = c.apply(&base, Path::new("/tmp")).unwrap_err().to_string();
        assert_eq!(e, "delay.m2s: a `trace` profile cannot be scaled (constant, sine, step or spikes only)");
        let t = Condition::named("y").apply(&base, Path::new("/tmp")).unwrap();
        assert_eq!(t["delay"]["m2s"]["file"].as_str(), Some("/tmp/d.csv"));
    }
}
