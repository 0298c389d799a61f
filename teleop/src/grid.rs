//! A sweep's grid: its axes (`KEY=START:STOP:N` or `KEY=V1,V2,...`), how an axis value
//! is set in a scenario's TOML table, how its points are numbered, and one point's
//! result (every joint's errors and the whole side's). [`crate::sweep`] runs the grid
//! and [`crate::heatmap`] draws it; both depend on this module, not on each other.

use anyhow::anyhow;
use common::sim::ErrorSummary;

/// One axis of the grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    pub key: String,
    /// The numbers set, or for an axis of words their positions 0, 1, ...
    pub values: Vec<f64>,
    /// The words set (`arrival,departure`); empty for a numeric axis.
    pub labels: Vec<String>,
}

impl Axis {
    /// A numeric axis.
    pub fn numeric(key: &str, values: Vec<f64>) -> Self {
        Self { key: key.into(), values, labels: Vec::new() }
    }

    /// The value at position `i` as written in the CSV.
    pub fn label(&self, i: usize) -> String {
        self.labels.get(i).cloned().unwrap_or_else(|| self.values[i].to_string())
    }

    fn toml_value(&self, i: usize, like: Option<&toml::Value>) -> toml::Value {
        match (self.labels.get(i), like) {
            (Some(word), _) => toml::Value::String(word.clone()),
            (None, Some(toml::Value::Integer(_))) if self.values[i].fract() == 0.0 => {
                toml::Value::Integer(self.values[i] as i64)
            }
            (None, _) => toml::Value::Float(self.values[i]),
        }
    }
}

/// Parses `KEY=START:STOP:N` or `KEY=V1,V2,...`.
pub fn parse_axis(text: &str) -> anyhow::Result<Axis> {
    let (key, range) =
        text.split_once('=').ok_or_else(|| anyhow!("--grid `{text}`: expected KEY=START:STOP:N or KEY=V1,V2,..."))?;
    let key = key.trim().to_string();
    if key.is_empty() {
        return Err(anyhow!("--grid `{text}`: empty key"));
    }
    let num = |s: &str| {
        s.trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| anyhow!("--grid `{text}`: `{s}` is not a finite number"))
    };
    let words = range.split(',').map(str::trim).collect::<Vec<_>>();
    if !range.contains(':') && words.iter().all(|w| w.parse::<f64>().is_err()) {
        if words.iter().any(|w| w.is_empty() || !w.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')) {
            return Err(anyhow!("--grid `{text}`: a list is numbers, or words of letters, digits, '-' and '_'"));
        }
        let values = (0..words.len()).map(|i| i as f64).collect();
        return Ok(Axis { key, values, labels: words.iter().map(|w| w.to_string()).collect() });
    }
    let values = if range.contains(':') {
        let parts: Vec<&str> = range.split(':').collect();
        if parts.len() != 3 {
            return Err(anyhow!("--grid `{text}`: expected START:STOP:N"));
        }
        let (a, b) = (num(parts[0])?, num(parts[1])?);
        let n: usize = parts[2]
            .trim()
            .parse()
            .ok()
            .filter(|&n| (1..=10_000).contains(&n))
            .ok_or_else(|| anyhow!("--grid `{text}`: N must be a whole number from 1 to 10000"))?;
        if n == 1 {
            vec![a]
        } else {
            (0..n).map(|i| a + (b - a) * i as f64 / (n - 1) as f64).collect()
        }
    } else {
        range.split(',').map(num).collect::<anyhow::Result<Vec<f64>>>()?
    };
    Ok(Axis { key, values, labels: Vec::new() })
}

/// Sets a dotted key in a TOML table to the axis's value `i`, creating intermediate
/// tables; `delay.*.X` sets both directions. The value keeps the scenario's types:
/// integers stay integers.
pub(crate) fn set_key(table: &mut toml::Table, key: &str, axis: &Axis, i: usize) -> anyhow::Result<()> {
    if let Some(rest) = key.strip_prefix("delay.*.") {
        set_key(table, &format!("delay.m2s.{rest}"), axis, i)?;
        return set_key(table, &format!("delay.s2m.{rest}"), axis, i);
    }
    let parts: Vec<&str> = key.split('.').collect();
    let mut t = table;
    for part in &parts[..parts.len() - 1] {
        t = t
            .entry(part.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .ok_or_else(|| anyhow!("--grid {key}: `{part}` is not a table"))?;
    }
    let last = parts[parts.len() - 1];
    let v = axis.toml_value(i, t.get(last));
    t.insert(last.to_string(), v);
    Ok(())
}

/// How many points the grid of `axes` has.
pub fn point_count(axes: &[Axis]) -> usize {
    axes.iter().map(|a| a.values.len()).product()
}

/// Point `flat` of the grid of `axes` (from 0, the last axis varying fastest) as its
/// index on each axis.
pub fn point_at(axes: &[Axis], mut flat: usize) -> Vec<usize> {
    let mut idx = vec![0; axes.len()];
    for (d, axis) in axes.iter().enumerate().rev() {
        idx[d] = flat % axis.values.len();
        flat /= axis.values.len();
    }
    idx
}

/// One scheme's errors at one grid point: the whole side's and each joint's.
#[derive(Debug, Clone, PartialEq)]
pub struct SchemeErrors {
    /// The whole side's: the only joint's for one joint, else [`ErrorSummary::whole`] of
    /// `joints` (as summary.json's).
    pub side: ErrorSummary,
    /// Each joint's, in joint order.
    pub joints: Vec<ErrorSummary>,
}

impl SchemeErrors {
    /// The errors of a side whose joints' errors are `joints`.
    pub fn of(joints: Vec<ErrorSummary>) -> Self {
        let side = match joints.as_slice() {
            [one] => *one,
            all => ErrorSummary::whole(all),
        };
        Self { side, joints }
    }
}

/// One grid point's result: each scheme's errors, in the order run, or why the point's
/// scenario is invalid.
#[derive(Debug, Clone)]
pub struct PointResult {
    pub idx: Vec<usize>,
    pub errors: Result<Vec<SchemeErrors>, String>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axes_parse_ranges_and_lists() {
        let a = parse_axis("delay.*.mean_s=0.1:0.5:5").unwrap();
        assert_eq!(a.key, "delay.*.mean_s");
        assert_eq!(a.values.len(), 5);
        assert!((a.values[2] - 0.3).abs() < 1e-15 && a.values[4] == 0.5);
        assert_eq!(parse_axis("master.Km=1,2,4").unwrap().values, vec![1.0, 2.0, 4.0]);
        for bad in ["master.Km", "=1,2", "master.Km=1:2", "master.Km=1:2:0", "master.Km=1,b", "x=1:2:nan"] {
            assert!(parse_axis(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn keys_set_both_directions_and_keep_integer_types() {
        let mut t: toml::Table = toml::from_str("seed = 3\n[delay.m2s]\nkind = \"sine\"\n").unwrap();
        set_key(&mut t, "delay.*.mean_s", &Axis::numeric("delay.*.mean_s", vec![0.25]), 0).unwrap();
        assert_eq!(t["delay"]["m2s"]["mean_s"].as_float(), Some(0.25));
        assert_eq!(t["delay"]["s2m"]["mean_s"].as_float(), Some(0.25));
        set_key(&mut t, "seed", &Axis::numeric("seed", vec![4.0]), 0).unwrap();
        assert_eq!(t["seed"].as_integer(), Some(4));
        assert!(set_key(&mut t, "seed.x", &Axis::numeric("seed.x", vec![1.0]), 0).is_err(), "seed is not a table");
    }

    #[test]
    fn points_are_numbered_with_the_last_axis_fastest() {
        let axes = [Axis::numeric("a", vec![1.0, 2.0]), Axis::numeric("b", vec![1.0, 2.0, 3.0])];
        assert_eq!(point_count(&axes), 6);
        let points: Vec<Vec<usize>> = (0..6).map(|i| point_at(&axes, i)).collect();
        assert_eq!(points, [[0, 0], [0, 1], [0, 2], [1, 0], [1, 1], [1, 2]]);
    }

    #[test]
    fn an_axis_of_words_sets_strings() {
        let a = parse_axis("delay.convention=arrival,departure").unwrap();
        assert_eq!((a.values.clone(), a.labels.clone()), (vec![0.0, 1.0], vec!["arrival".into(), "departure".into()]));
        let mut t = toml::Table::new();
        set_key(&mut t, &a.key, &a, 1).unwrap();
        assert_eq!(t["delay"]["convention"].as_str(), Some("departure"));
        assert_eq!(a.label(0), "arrival");
        assert!(parse_axis("delay.convention=arrival,a b").is_err());
    }
}
