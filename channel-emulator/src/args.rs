//! The emulator's command line, its parsers (loss, blackout windows, profile overrides)
//! and the [`Plan`] they make: everything checked before the network is touched, so
//! that each error here is bad input (exit 2) with a one-line message naming the flag.

use anyhow::anyhow;
use clap::Parser;
use common::channel::Loss;
use common::delay::ChannelDelay;
use common::scenario::{DelaySpec, Scenario, ScenarioSpec};
use runtime::clock::{ClockArgs, LocalClock};
use runtime::keys::Keys;
use runtime::net::ZenohArgs;
use std::path::{Path, PathBuf};

/// The emulator's command line.
#[derive(Debug, Parser)]
#[command(
    version,
    about = "Injects delay, jitter and loss between master and slave \
             (see the book, docs/src/guide/networked.md, \"The channel emulator\")",
    long_about = None
)]
pub struct Cli {
    /// The scenario file: its [delay] m2s and s2m profiles are injected.
    pub scenario: PathBuf,
    /// The run's name (as given to master and slave); repeat to serve several runs.
    #[arg(long, default_value = "default")]
    pub run: Vec<String>,
    /// Master-to-slave profile instead of the scenario's, as a TOML inline table,
    /// e.g. '{ kind = "constant", delay_s = 0.1 }'.
    #[arg(long, value_name = "PROFILE")]
    pub m2s: Option<String>,
    /// Slave-to-master profile instead of the scenario's.
    #[arg(long, value_name = "PROFILE")]
    pub s2m: Option<String>,
    /// Bernoulli loss probability master-to-slave (default: the scenario's
    /// `[channel] loss_m2s`).
    #[arg(long)]
    pub loss_m2s: Option<f64>,
    /// Bernoulli loss probability slave-to-master (default: `[channel] loss_s2m`).
    #[arg(long)]
    pub loss_s2m: Option<f64>,
    /// Gilbert-Elliott loss master-to-slave: p_good_to_bad,p_bad_to_good,loss_good,loss_bad.
    #[arg(long, value_name = "P,P,P,P")]
    pub gilbert_m2s: Option<String>,
    /// Gilbert-Elliott loss slave-to-master.
    #[arg(long, value_name = "P,P,P,P")]
    pub gilbert_s2m: Option<String>,
    /// Seed of the loss processes (default: the scenario's `[channel] seed`).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Drop every master-to-slave sample stamped in FROM:TO (seconds of run time), a
    /// blackout of that direction, e.g. 4:7 (repeatable; added to the scenario's
    /// `[channel] blackout_m2s`).
    #[arg(long, value_name = "FROM:TO")]
    pub blackout_m2s: Vec<String>,
    /// Drop every slave-to-master sample stamped in FROM:TO (repeatable).
    #[arg(long, value_name = "FROM:TO")]
    pub blackout_s2m: Vec<String>,
    /// Never release a sample before one that came in earlier (per direction).
    #[arg(long)]
    pub preserve_order: bool,
    /// Folder for emulator.json (default: runs/<run>/emulator).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Seconds to wait for a master to start the run (default: as long as it takes).
    #[arg(long)]
    pub handshake_timeout: Option<f64>,
    #[command(flatten)]
    pub clock: ClockArgs,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// The release thread's real-time mode (`--rt`, as the sides').
    #[command(flatten)]
    pub rt: runtime::rt::RtArgs,
    /// With a key, the emulator forwards only samples with a valid code (their code
    /// unchanged) and counts the others; without one it forwards every attachment as it
    /// came.
    #[command(flatten)]
    pub auth: runtime::auth::AuthArgs,
}

/// `p` if it is a probability, else an error naming `--flag`.
pub fn probability(flag: &str, p: f64) -> anyhow::Result<f64> {
    if (0.0..=1.0).contains(&p) {
        Ok(p)
    } else {
        Err(anyhow!("--{flag}: a probability must be in [0, 1], got {p}"))
    }
}

/// A direction's loss model: Gilbert-Elliott if `gilbert` is given, else Bernoulli `p`
/// (none for 0), else the scenario's `scenario`.
pub fn loss_or(flag: &str, p: Option<f64>, gilbert: &Option<String>, scenario: &Loss) -> anyhow::Result<Loss> {
    match (p, gilbert) {
        (None, None) => Ok(scenario.clone()),
        (p, g) => loss(flag, p.unwrap_or(0.0), g),
    }
}

/// A direction's loss model: Gilbert-Elliott if `gilbert` is given, else Bernoulli `p`
/// (none for 0).
pub fn loss(flag: &str, p: f64, gilbert: &Option<String>) -> anyhow::Result<Loss> {
    if let Some(spec) = gilbert {
        let v: Vec<f64> = spec
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| anyhow!("--gilbert-{flag}: expected four numbers, got `{spec}`"))?;
        if v.len() != 4 {
            return Err(anyhow!("--gilbert-{flag}: expected p_gb,p_bg,loss_good,loss_bad, got `{spec}`"));
        }
        for &x in &v {
            probability(&format!("gilbert-{flag}"), x)?;
        }
        return Ok(Loss::GilbertElliott { p_gb: v[0], p_bg: v[1], loss_good: v[2], loss_bad: v[3] });
    }
    let p = probability(&format!("loss-{flag}"), p)?;
    Ok(if p > 0.0 { Loss::Bernoulli { p } } else { Loss::None })
}

/// The blackout windows of a direction, in ns of run time.
pub fn blackouts(flag: &str, specs: &[String]) -> anyhow::Result<Vec<(i64, i64)>> {
    specs
        .iter()
        .map(|spec| {
            let bad = || anyhow!("--blackout-{flag}: expected FROM:TO in seconds with 0 <= FROM < TO, got `{spec}`");
            let (a, b) = spec.split_once(':').ok_or_else(bad)?;
            let (a, b): (f64, f64) = (a.trim().parse().map_err(|_| bad())?, b.trim().parse().map_err(|_| bad())?);
            if !(a.is_finite() && b.is_finite() && 0.0 <= a && a < b) {
                return Err(bad());
            }
            Ok(((a * 1e9).round() as i64, (b * 1e9).round() as i64))
        })
        .collect()
}

/// The scenario's profile for a direction, or the flag's TOML table validated the same way.
pub fn profile(scenario: &Scenario, flag: &str, spec: &Option<String>) -> anyhow::Result<ChannelDelay> {
    let Some(text) = spec else {
        return Ok(if flag == "m2s" { scenario.delay_m2s.clone() } else { scenario.delay_s2m.clone() });
    };
    let parsed: DelaySpec = toml::from_str(&format!("p = {text}"))
        .map_err(|e| anyhow!("--{flag}: {}", e.message().replace('\n', " ")))
        .and_then(|t: toml::Table| {
            t["p"].clone().try_into().map_err(|e: toml::de::Error| anyhow!("--{flag}: {}", e.message()))
        })?;
    let mut spec = ScenarioSpec { delay: scenario.spec.delay.clone(), ..scenario.spec.clone() };
    if flag == "m2s" {
        spec.delay.m2s = parsed;
    } else {
        spec.delay.s2m = parsed;
    }
    let s = Scenario::from_spec(spec, &format!("--{flag}"), Path::new("."), "flag").map_err(|e| anyhow!("{e}"))?;
    Ok(if flag == "m2s" { s.delay_m2s } else { s.delay_s2m })
}

/// Everything checked before the network is touched: errors here are bad input.
#[derive(Debug)]
pub struct Plan {
    pub cli: Cli,
    pub scenario: Scenario,
    pub profiles: [ChannelDelay; 2],
    pub losses: [Loss; 2],
    pub dark: [Vec<(i64, i64)>; 2],
    /// The loss processes' seed: lane `i` draws from `seed + i`.
    pub seed: u64,
    pub runs: Vec<Keys>,
    pub out: PathBuf,
    pub clock: LocalClock,
    /// Real-time mode for the release thread, checked (`--rt`).
    pub realtime: Option<runtime::rt::RealTime>,
    /// The runs' authentication key (`--auth-key`), if any.
    pub auth: runtime::auth::Auth,
}

/// Validates the command line and loads the scenario.
pub fn plan(cli: Cli) -> anyhow::Result<Plan> {
    let scenario = Scenario::load(&cli.scenario).map_err(|e| anyhow!("{e}"))?;
    let profiles = [profile(&scenario, "m2s", &cli.m2s)?, profile(&scenario, "s2m", &cli.s2m)?];
    let [im, is] = &scenario.impairments;
    let losses = [
        loss_or("m2s", cli.loss_m2s, &cli.gilbert_m2s, &im.loss)?,
        loss_or("s2m", cli.loss_s2m, &cli.gilbert_s2m, &is.loss)?,
    ];
    let with_scenario = |mut w: Vec<(i64, i64)>, from: &[(i64, i64)]| {
        w.extend_from_slice(from);
        w
    };
    let dark = [
        with_scenario(blackouts("m2s", &cli.blackout_m2s)?, &im.blackouts),
        with_scenario(blackouts("s2m", &cli.blackout_s2m)?, &is.blackouts),
    ];
    let seed = cli.seed.unwrap_or(scenario.loss_seed);
    let runs: Vec<Keys> = cli.run.iter().map(|r| Keys::new(r)).collect::<anyhow::Result<_>>()?;
    let out = cli.out.clone().unwrap_or_else(|| Path::new("runs").join(&cli.run[0]).join("emulator"));
    let clock = cli.clock.clock()?;
    if let Some(t) = cli.handshake_timeout.filter(|t| !(t.is_finite() && *t > 0.0)) {
        return Err(anyhow!("--handshake-timeout: must be a positive number of seconds, got {t}"));
    }
    let realtime = cli.rt.prepare().map_err(|e| anyhow!(e))?;
    let auth = cli.auth.load()?;
    Ok(Plan { cli, scenario, profiles, losses, dark, seed, runs, out, clock, realtime, auth })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn probabilities_and_losses() {
        assert_eq!(probability("loss-m2s", 0.25).unwrap(), 0.25);
        let e = probability("loss-m2s", 1.5).unwrap_err().to_string();
        assert_eq!(e, "--loss-m2s: a probability must be in [0, 1], got 1.5");
        assert_eq!(loss("m2s", 0.0, &None).unwrap(), Loss::None);
        assert_eq!(loss("s2m", 0.1, &None).unwrap(), Loss::Bernoulli { p: 0.1 });
        let ge = loss("m2s", 0.0, &Some("0.1, 0.2,0,1".into())).unwrap();
        assert_eq!(ge, Loss::GilbertElliott { p_gb: 0.1, p_bg: 0.2, loss_good: 0.0, loss_bad: 1.0 });
        for (spec, says) in [
            ("0.1,0.2", "--gilbert-m2s: expected p_gb,p_bg,loss_good,loss_bad, got `0.1,0.2`"),
            ("a,b,c,d", "--gilbert-m2s: expected four numbers, got `a,b,c,d`"),
            ("0.1,0.2,0,2", "--gilbert-m2s: a probability must be in [0, 1], got 2"),
        ] {
            assert_eq!(loss("m2s", 0.0, &Some(spec.into())).unwrap_err().to_string(), says);
        }
    }

    #[test]
    fn blackout_windows_in_ns() {
        let w = blackouts("m2s", &["4:7".into(), " 0.5 : 1.25".into()]).unwrap();
        assert_eq!(w, vec![(4_000_000_000, 7_000_000_000), (500_000_000, 1_250_000_000)]);
        for bad in ["7:4", "4", "-1:2", "a:b", "1:inf", "3:3"] {
            let e = blackouts("s2m", &[bad.into()]).unwrap_err().to_string();
            assert!(e.starts_with("--blackout-s2m: expected FROM:TO") && e.ends_with(&format!("got `{bad}`")), "{e}");
        }
    }

    #[test]
    fn a_profile_flag_replaces_one_direction_and_is_validated() {
        let paper = Scenario::paper();
        // The scenario's own: T(t) = 0.4 + 0.2 sin t read at the arrival, so a sample
        // stamped 0 comes out at the t with t - T(t) = 0.
        let t = profile(&paper, "m2s", &None).unwrap().release_ns(0) as f64 * 1e-9;
        assert!((t - 0.4 - 0.2 * t.sin()).abs() < 1e-8, "{t}");
        let flat = profile(&paper, "s2m", &Some("{ kind = \"constant\", delay_s = 0.1 }".into())).unwrap();
        assert_eq!(flat.release_ns(2_000_000_000), 2_100_000_000);
        let e = profile(&paper, "m2s", &Some("{ kind = \"constant\", delay_s = 5.0 }".into())).unwrap_err();
        assert!(e.to_string().starts_with("--m2s"), "{e}");
        let e = profile(&paper, "s2m", &Some("{ kind = ".into())).unwrap_err().to_string();
        assert!(e.starts_with("--s2m: ") && !e.contains('\n'), "{e}");
    }
}
