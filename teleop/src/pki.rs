//! `teleop pki`: everything a secure run needs, for a named set of hosts. A CA, one
//! leaf certificate per role (common name = the role, subject alternative name = its
//! host, for both server and client authentication), and each role's Zenoh
//! configuration (JSON5: endpoints, mutual TLS, access control) for `--zenoh-config`.
//! With `--router`, the router layout: also one certificate and one `zenohd`
//! configuration per router, which then enforces the access control, and each role's
//! configuration makes it a client of its router. Where the processes are is [`hosts`];
//! the peers' policy and configurations are [`policy`], the routers' [`router`]; this
//! module makes the keys and writes the files.

pub mod hosts;
pub mod policy;
pub mod router;

use crate::Failure;
use anyhow::{anyhow, Context};
use hosts::{Host, RouterHost};
use policy::{Files, Role, Transport};
use runtime::keys::Keys;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

/// The CA's common name (its only distinguished-name attribute).
pub const CA_COMMON_NAME: &str = "teleop-ca";

#[derive(Debug, clap::Args)]
pub struct PkiArgs {
    /// Where each process is reached, comma-separated ROLE=HOST[:PORT] for master, slave
    /// and emulator, and optionally operator (a force device, `teleop force`) and watcher
    /// (read-only: `teleop ls`, which lists the run and may do nothing else). HOST goes
    /// into the role's certificate and into its peers' endpoints; PORT defaults to 7447;
    /// an IPv6 address takes brackets before a port. With --router, ROLE=HOST[@ROUTER]:
    /// no port (a client listens on none) and the router it is a client of, which may go
    /// unsaid when there is one router.
    #[arg(long, value_name = "ROLE=HOST[:PORT],...")]
    pub hosts: String,
    /// A Zenoh router (zenohd) the processes are clients of, NAME=HOST[:PORT]
    /// (repeatable; PORT defaults to 7447): its certificate (common name NAME) and its
    /// configuration NAME.json5 are written too, it enforces the access control, and
    /// each router connects to those given before it.
    #[arg(long = "router", value_name = "NAME=HOST[:PORT]")]
    pub routers: Vec<String>,
    /// Folder for the files; refused if it already holds a CA. The configurations name
    /// the certificate files by this path, so start each process from the folder this
    /// path is relative to.
    #[arg(long, default_value = "pki")]
    pub out: PathBuf,
    /// The run the access rules are for (the --run of master, slave and emulator), or
    /// `*` for every run.
    #[arg(long, default_value = "default")]
    pub run: String,
    /// The secure link: QUIC (UDP) or TLS over TCP (see the book, "TLS, mutual TLS and access control").
    #[arg(long, value_enum, default_value = "quic")]
    pub transport: Transport,
    /// Days the certificates are valid for.
    #[arg(long, default_value_t = 365)]
    pub days: u32,
}

/// Every file `teleop pki` writes in `out` for the parties `stems` (the roles' names,
/// then the routers'): the CA's certificate and key, then per party its certificate,
/// key and configuration.
pub fn file_names(stems: &[&str]) -> Vec<String> {
    let mut names = vec!["ca.pem".to_string(), "ca-key.pem".to_string()];
    for stem in stems {
        names.extend([format!("{stem}.pem"), format!("{stem}-key.pem"), format!("{stem}.json5")]);
    }
    names
}

pub fn run(args: &PkiArgs) -> Result<(), Failure> {
    let routers = hosts::parse_routers(&args.routers).map_err(|why| Failure::Input(anyhow!("--router: {why}")))?;
    let hosts = hosts::parse_hosts(&args.hosts, &routers).map_err(|why| Failure::Input(anyhow!("--hosts: {why}")))?;
    let keys = Keys::pattern(&args.run).map_err(|e| Failure::Input(anyhow!("{e} (or `*` for every run)")))?;
    if args.days == 0 {
        return Err(Failure::Input(anyhow!("--days: must be at least 1")));
    }
    let out = &args.out;
    if out.join("ca.pem").exists() {
        return Err(Failure::Input(anyhow!(
            "--out {}: it already holds a CA (ca.pem); remove it or choose another folder",
            out.display()
        )));
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let validity = Validity::from_now(args.days);
    let (ca, ca_key) = make_ca(validity).map_err(|e| anyhow!("cannot make the CA: {e}"))?;
    write(&out.join("ca.pem"), &ca.pem(), false)?;
    write(&out.join("ca-key.pem"), &ca_key, true)?;
    let ca_path = out.join("ca.pem");
    // One party's certificate, key and configuration: `config` gets the files' paths.
    let party = |stem: &str, host: &str, config: &dyn Fn(Files<'_>) -> String| -> Result<(), Failure> {
        let (cert, key) =
            make_leaf(stem, host, &ca, validity).map_err(|e| anyhow!("cannot make the {stem} certificate: {e}"))?;
        let (cert_path, key_path) = (out.join(format!("{stem}.pem")), out.join(format!("{stem}-key.pem")));
        write(&cert_path, &cert, false)?;
        write(&key_path, &key, true)?;
        let files = Files { ca: &ca_path, cert: &cert_path, key: &key_path };
        write(&out.join(format!("{stem}.json5")), &config(files), false)
    };
    for h in &hosts {
        let router = routers.iter().find(|r| h.router.as_deref() == Some(&r.name));
        party(h.role.name(), &h.host, &|files| match router {
            Some(r) => router::client_config(h, r, args.transport, &keys, files),
            None => policy::zenoh_config(h.role, &hosts, args.transport, &keys, files),
        })?;
    }
    for r in &routers {
        party(&r.name, &r.host, &|files| router::router_config(r, &routers, &hosts, args.transport, &keys, files))?;
    }
    let stems: Vec<&str> = hosts.iter().map(|h| h.role.name()).chain(routers.iter().map(|r| r.name.as_str())).collect();
    tracing::info!("wrote {} in {}", file_names(&stems).join(", "), out.display());
    tracing::info!("keep ca-key.pem off the hosts: each needs ca.pem and its own three files");
    print_commands(args, &hosts, &routers);
    Ok(())
}

/// Logs how to start each router and process with its files.
fn print_commands(args: &PkiArgs, hosts: &[Host], routers: &[RouterHost]) {
    let out = &args.out;
    for r in routers {
        tracing::info!(
            "router {} ({}): zenohd --config {}",
            r.name,
            r.endpoint(args.transport),
            out.join(format!("{}.json5", r.name)).display()
        );
    }
    let run = if args.run == "*" { "RUN".to_string() } else { args.run.clone() };
    for (role, exe) in [(Role::Emulator, "channel-emulator"), (Role::Slave, "slave"), (Role::Master, "master")] {
        let at = hosts.iter().find(|h| h.role == role).expect("required roles are present");
        let place = match &at.router {
            Some(r) => format!("{}, a client of {r}", at.host),
            None => at.endpoint(args.transport),
        };
        tracing::info!(
            "{} ({place}): {exe} SCENARIO --run {run} --zenoh-config {}",
            role.name(),
            out.join(format!("{}.json5", role.name())).display()
        );
    }
    if hosts.iter().any(|h| h.role == Role::Watcher) {
        let config = out.join("watcher.json5");
        tracing::info!("watcher (read-only): teleop ls --zenoh-config {}", config.display());
    }
}

#[derive(Debug, Clone, Copy)]
struct Validity {
    not_before: SystemTime,
    not_after: SystemTime,
}

impl Validity {
    /// From an hour ago (clocks of the hosts may disagree a little) for `days`.
    fn from_now(days: u32) -> Self {
        let now = SystemTime::now();
        Validity {
            not_before: now - Duration::from_secs(3600),
            not_after: now + Duration::from_secs(u64::from(days) * 86_400),
        }
    }

    fn apply(self, params: &mut rcgen::CertificateParams) {
        params.not_before = self.not_before.into();
        params.not_after = self.not_after.into();
    }
}

/// The CA: a self-signed certificate with common name [`CA_COMMON_NAME`], and its key (PEM).
fn make_ca(validity: Validity) -> Result<(rcgen::CertifiedIssuer<'static, rcgen::KeyPair>, String), rcgen::Error> {
    let params = ca_params(validity);
    let key = rcgen::KeyPair::generate()?;
    let key_pem = key.serialize_pem();
    Ok((rcgen::CertifiedIssuer::self_signed(params, key)?, key_pem))
}

/// The CA's parameters: whoever holds `ca-key.pem` can sign more leaves with them
/// (`rcgen::Issuer::new(ca_params(..), key)`), as the access-control test does.
fn ca_params(validity: Validity) -> rcgen::CertificateParams {
    let mut params = rcgen::CertificateParams::default();
    params.distinguished_name = rcgen::DistinguishedName::new();
    params.distinguished_name.push(rcgen::DnType::CommonName, CA_COMMON_NAME);
    params.is_ca = rcgen::IsCa::Ca(rcgen::BasicConstraints::Unconstrained);
    params.key_usages = vec![rcgen::KeyUsagePurpose::KeyCertSign, rcgen::KeyUsagePurpose::CrlSign];
    validity.apply(&mut params);
    params
}

/// A party's certificate and key (PEM): common name `name` (a role's or a router's),
/// `host` as subject alternative name (an IP address or a DNS name), server and client
/// authentication.
fn make_leaf(
    name: &str,
    host: &str,
    ca: &rcgen::Issuer<'_, rcgen::KeyPair>,
    validity: Validity,
) -> Result<(String, String), rcgen::Error> {
    let mut params = rcgen::CertificateParams::new(vec![host.to_string()])?;
    params.distinguished_name = rcgen::DistinguishedName::new();
    params.distinguished_name.push(rcgen::DnType::CommonName, name);
    params.key_usages = vec![rcgen::KeyUsagePurpose::DigitalSignature];
    params.extended_key_usages =
        vec![rcgen::ExtendedKeyUsagePurpose::ServerAuth, rcgen::ExtendedKeyUsagePurpose::ClientAuth];
    params.use_authority_key_identifier_extension = true;
    validity.apply(&mut params);
    let key = rcgen::KeyPair::generate()?;
    let cert = params.signed_by(&key, ca)?;
    Ok((cert.pem(), key.serialize_pem()))
}

/// Writes `text` to `path`; private keys readable by their owner only.
fn write(path: &Path, text: &str, private: bool) -> Result<(), Failure> {
    use std::io::Write;
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create(true).truncate(true);
    #[cfg(unix)]
    if private {
        use std::os::unix::fs::OpenOptionsExt;
        options.mode(0o600);
    }
    #[cfg(not(unix))]
    let _ = private;
    let mut file = options.open(path).with_context(|| format!("cannot create {}", path.display()))?;
    file.write_all(text.as_bytes()).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_leaf_names_its_role_and_host_and_is_signed_by_the_ca() {
        let validity = Validity::from_now(2);
        let (ca, _) = make_ca(validity).unwrap();
        let (cert, key) = make_leaf("slave", "192.0.2.20", &ca, validity).unwrap();
        assert!(cert.starts_with("-----BEGIN CERTIFICATE-----") && key.contains("PRIVATE KEY"));
        // The DER holds the common name and the IP address's four bytes.
        let body: String = cert.lines().filter(|l| !l.starts_with("-----")).collect();
        let bytes = base64_decode(&body);
        assert!(bytes.windows(5).any(|w| w == b"slave"), "no CN=slave");
        assert!(bytes.windows(4).any(|w| w == [192, 0, 2, 20]), "no IP SAN");
        assert!(bytes.windows(9).any(|w| w == CA_COMMON_NAME.as_bytes()), "issuer is not the CA");
    }

    /// A plain base64 decoder for the test (no dependency for it).
    fn base64_decode(s: &str) -> Vec<u8> {
        let val = |c: u8| match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            _ => 63,
        };
        let digits: Vec<u8> = s.bytes().filter(|&c| c != b'=').map(val).collect();
        digits
            .chunks(4)
            .flat_map(|c| {
                let n = c.iter().enumerate().fold(0u32, |n, (i, &d)| n | u32::from(d) << (18 - 6 * i));
                let b = n.to_be_bytes();
                b[1..c.len()].to_vec()
            })
            .collect()
    }
}
