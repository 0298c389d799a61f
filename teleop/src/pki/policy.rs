//! Who may publish where, and each role's Zenoh configuration: pure text generation, no
//! file and no key. The policy is one table, [`Role::puts`]: the keys a role publishes on.
//! Every process carries the same rules and enforces them on what it accepts from each
//! link (ingress), by the common name of the certificate the peer showed on that link; it
//! sends only its own keys, and only to the three roles of the run (egress). Zenoh
//! applies the rules per link, to the neighbour at the other end, so the rules assume
//! what the layout gives: every process connected directly to the processes it hears.

use runtime::keys::{Direction, Keys};
use std::fmt::Write;
use std::path::Path;

/// A process of a secure run, named by the common name of its certificate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Role {
    Master,
    Slave,
    Emulator,
    /// An external force device driver (`teleop force`); optional.
    Operator,
}

impl Role {
    pub const ALL: [Role; 4] = [Role::Master, Role::Slave, Role::Emulator, Role::Operator];

    /// The certificate's common name and the stem of the role's files.
    pub fn name(self) -> &'static str {
        match self {
            Role::Master => "master",
            Role::Slave => "slave",
            Role::Emulator => "emulator",
            Role::Operator => "operator",
        }
    }

    pub fn parse(name: &str) -> Option<Role> {
        Role::ALL.into_iter().find(|r| r.name() == name)
    }

    /// The keys only this role may put on. The master: its samples, the clock replies
    /// and the control key; the slave: its samples, clock requests, control; the
    /// emulator: what it forwards to both receivers, clock requests, control; the
    /// operator: the external force. Nobody else may put anything.
    pub fn puts(self, keys: &Keys) -> Vec<String> {
        match self {
            Role::Master => vec![keys.tx(Direction::M2s), keys.clock_reply(), keys.control()],
            Role::Slave => vec![keys.tx(Direction::S2m), keys.clock_request(), keys.control()],
            Role::Emulator => {
                vec![keys.rx(Direction::M2s), keys.rx(Direction::S2m), keys.clock_request(), keys.control()]
            }
            Role::Operator => vec![keys.operator_force()],
        }
    }

    /// The keys of the role's presence (`runtime::presence`): its liveliness token,
    /// whatever its scheme, and its status queryable; only this role may declare them.
    pub fn presence(self, keys: &Keys) -> Vec<String> {
        vec![keys.live_token(self.name(), "*"), keys.status(self.name())]
    }

    /// Whether the role opens a listener (the operator's device only connects).
    pub fn listens(self) -> bool {
        self != Role::Operator
    }

    /// The roles this one connects to: the slave to the emulator, the master to both,
    /// the operator's device to the master (docs/src/guide/two-hosts.md, plus the device).
    pub fn connects_to(self) -> &'static [Role] {
        match self {
            Role::Emulator => &[],
            Role::Slave => &[Role::Emulator],
            Role::Master => &[Role::Slave, Role::Emulator],
            Role::Operator => &[Role::Master],
        }
    }
}

/// The secure link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Transport {
    /// QUIC (quinn on rustls, TLS 1.3): `quic/HOST:PORT`, UDP.
    Quic,
    /// TLS over TCP: `tls/HOST:PORT`.
    Tls,
}

impl Transport {
    pub fn scheme(self) -> &'static str {
        match self {
            Transport::Quic => "quic",
            Transport::Tls => "tls",
        }
    }
}

/// Where a role is reached: its certificate names `host`, its peers connect to
/// `host:port`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Host {
    pub role: Role,
    pub host: String,
    pub port: u16,
}

/// The port when `--hosts` gives none: Zenoh's.
pub const DEFAULT_PORT: u16 = 7447;

impl Host {
    pub fn endpoint(&self, transport: Transport) -> String {
        let host = if self.host.contains(':') { format!("[{}]", self.host) } else { self.host.clone() };
        format!("{}/{host}:{}", transport.scheme(), self.port)
    }
}

/// A `--hosts` value that is refused: what is wrong, with which item or role.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum HostsError {
    #[error("expected ROLE=HOST[:PORT], got `{0}`")]
    Item(String),
    #[error("`{item}`: the role must be one of master, slave, emulator, operator, got `{role}`")]
    Role { item: String, role: String },
    #[error("{} is given twice", .0.name())]
    Twice(Role),
    /// The item's address is not `HOST[:PORT]`, for the reason `why`.
    #[error("`{item}`: {why}")]
    Address { item: String, why: String },
    /// Two roles that listen would share one address.
    #[error("{} and {} are both at {host}:{port}", .first.name(), .second.name())]
    SameAddress { first: Role, second: Role, host: String, port: u16 },
    #[error("no host for the {} (master, slave and emulator are required)", .0.name())]
    Missing(Role),
}

/// Parses `ROLE=HOST[:PORT],...` (an IPv6 address in brackets when a port follows):
/// master, slave and emulator once each, the operator at most once.
pub fn parse_hosts(spec: &str) -> Result<Vec<Host>, HostsError> {
    let mut hosts: Vec<Host> = Vec::new();
    for item in spec.split(',').map(str::trim) {
        let (role, addr) = item.split_once('=').ok_or_else(|| HostsError::Item(item.to_string()))?;
        let role = Role::parse(role.trim())
            .ok_or_else(|| HostsError::Role { item: item.to_string(), role: role.trim().to_string() })?;
        if hosts.iter().any(|h| h.role == role) {
            return Err(HostsError::Twice(role));
        }
        let (host, port) =
            split_host_port(addr.trim()).map_err(|why| HostsError::Address { item: item.to_string(), why })?;
        // Two listeners on one address cannot be (the operator's device only connects).
        if let Some(other) =
            hosts.iter().find(|h| h.host == host && h.port == port && h.role.listens() && role.listens())
        {
            return Err(HostsError::SameAddress { first: other.role, second: role, host, port });
        }
        hosts.push(Host { role, host, port });
    }
    for role in [Role::Master, Role::Slave, Role::Emulator] {
        if !hosts.iter().any(|h| h.role == role) {
            return Err(HostsError::Missing(role));
        }
    }
    hosts.sort_by_key(|h| h.role);
    Ok(hosts)
}

fn split_host_port(addr: &str) -> Result<(String, u16), String> {
    let (host, port) = if let Some(rest) = addr.strip_prefix('[') {
        let (host, after) = rest.split_once(']').ok_or("an IPv6 address opened with `[` must close with `]`")?;
        match after {
            "" => (host, None),
            p => (host, Some(p.strip_prefix(':').ok_or("expected `:PORT` after `]`")?)),
        }
    } else {
        match addr.matches(':').count() {
            0 => (addr, None),
            1 => addr.split_once(':').map(|(h, p)| (h, Some(p))).expect("one colon"),
            _ => (addr, None), // a bare IPv6 address
        }
    };
    if host.is_empty() || host.chars().any(|c| c.is_whitespace() || matches!(c, '/' | '[' | ']' | '=' | ',')) {
        return Err(format!("`{host}` is not a host name or address"));
    }
    let port = match port {
        None => DEFAULT_PORT,
        Some(p) => match p.parse::<u16>() {
            Ok(n) if n > 0 => n,
            _ => return Err(format!("the port must be in 1..=65535, got `{p}`")),
        },
    };
    Ok((host.to_string(), port))
}

/// The files a role's configuration names.
#[derive(Debug, Clone, Copy)]
pub struct Files<'a> {
    pub ca: &'a Path,
    pub cert: &'a Path,
    pub key: &'a Path,
}

fn quoted(s: &str) -> String {
    serde_json::to_string(s).expect("a string serialises")
}

fn list(items: &[String]) -> String {
    format!("[{}]", items.iter().map(|s| quoted(s)).collect::<Vec<_>>().join(", "))
}

fn path(p: &Path) -> String {
    quoted(&p.display().to_string())
}

/// `role`'s Zenoh configuration (JSON5, with comments): peer mode, no scouting, its
/// endpoints, mutual TLS with `files`, and the access control of the run `keys`.
pub fn zenoh_config(role: Role, hosts: &[Host], transport: Transport, keys: &Keys, files: Files<'_>) -> String {
    let at = |r: Role| hosts.iter().find(|h| h.role == r);
    let listen: Vec<String> = at(role).filter(|_| role.listens()).map(|h| h.endpoint(transport)).into_iter().collect();
    let connect: Vec<String> =
        role.connects_to().iter().filter_map(|&r| at(r)).map(|h| h.endpoint(transport)).collect();
    let mut s = String::new();
    let w = &mut s;
    let _ = writeln!(
        w,
        "// The {} of run `{}`: written by `teleop pki` (see the book, \"TLS, mutual TLS and access control\").",
        role.name(),
        keys.run()
    );
    let _ =
        writeln!(w, "// Give it to the process with --zenoh-config; --listen and --connect override the endpoints.");
    let _ = writeln!(w, "{{");
    let _ = writeln!(w, "  mode: \"peer\",");
    let _ = writeln!(w, "  // Explicit endpoints only: peers are not discovered, they are named.");
    let _ = writeln!(w, "  scouting: {{ multicast: {{ enabled: false }} }},");
    let _ = writeln!(w, "  listen: {{ endpoints: {} }},", list(&listen));
    let _ = writeln!(w, "  connect: {{ endpoints: {} }},", list(&connect));
    let _ = writeln!(w, "  transport: {{");
    let _ = writeln!(w, "    link: {{");
    let _ = writeln!(w, "      // Read by both the tls/ and the quic/ links.");
    let _ = writeln!(w, "      tls: {{");
    let _ = writeln!(w, "        root_ca_certificate: {}, // trust only this CA", path(files.ca));
    let _ = writeln!(w, "        listen_certificate: {}, // shown to peers that connect here", path(files.cert));
    let _ = writeln!(w, "        listen_private_key: {},", path(files.key));
    let _ = writeln!(w, "        connect_certificate: {}, // shown when this process connects", path(files.cert));
    let _ = writeln!(w, "        connect_private_key: {},", path(files.key));
    let _ = writeln!(w, "        enable_mtls: true, // require and show client certificates");
    let _ = writeln!(w, "        verify_name_on_connect: true, // the peer's certificate must name its address");
    let _ = writeln!(w, "      }},");
    let _ = writeln!(w, "    }},");
    let _ = writeln!(w, "  }},");
    s += &access_control(role, keys);
    s += "}\n";
    s
}

/// The `access_control` section of `role`'s configuration.
fn access_control(role: Role, keys: &Keys) -> String {
    let mut s = String::new();
    let w = &mut s;
    let _ = writeln!(w, "  // Who may publish where. Each link is judged by the common name of the certificate");
    let _ = writeln!(w, "  // its peer showed; whatever no rule allows is denied, in both directions.");
    let _ = writeln!(w, "  access_control: {{");
    let _ = writeln!(w, "    enabled: true,");
    let _ = writeln!(w, "    default_permission: \"deny\",");
    let _ = writeln!(w, "    rules: [");
    let _ = writeln!(w, "      // What each role may put, accepted only from a link to that role.");
    for r in Role::ALL {
        let _ = writeln!(
            w,
            "      {{ id: \"{}-puts\", messages: [\"put\"], flows: [\"ingress\"], permission: \"allow\", key_exprs: {} }},",
            r.name(),
            list(&r.puts(keys))
        );
    }
    let _ = writeln!(
        w,
        "      // What this process, the {}, may send: its own keys, to master, slave and emulator.",
        role.name()
    );
    let _ = writeln!(
        w,
        "      {{ id: \"own-puts\", messages: [\"put\"], flows: [\"egress\"], permission: \"allow\", key_exprs: {} }},",
        list(&role.puts(keys))
    );
    let _ = writeln!(w, "      // Each role's liveliness token and status queryable, from a link to that role; this");
    let _ = writeln!(w, "      // process's own, to master, slave and emulator; asking for them, within the run.");
    for r in Role::ALL {
        let _ = writeln!(
            w,
            "      {{ id: \"{}-presence\", messages: [\"liveliness_token\", \"declare_queryable\"], flows: [\"ingress\"], permission: \"allow\", key_exprs: {} }},",
            r.name(),
            list(&r.presence(keys))
        );
    }
    let _ = writeln!(
        w,
        "      {{ id: \"own-presence\", messages: [\"liveliness_token\", \"declare_queryable\"], flows: [\"egress\"], permission: \"allow\", key_exprs: {} }},",
        list(&role.presence(keys))
    );
    let _ = writeln!(
        w,
        "      {{ id: \"presence-queries\", messages: [\"liveliness_query\", \"declare_liveliness_subscriber\", \"query\", \"reply\"], flows: [\"ingress\", \"egress\"], permission: \"allow\", key_exprs: {} }},",
        list(&[keys.live_tokens(), keys.statuses()])
    );
    let _ = writeln!(w, "      // Subscriptions within the run, both ways, so that the samples are routed.");
    let _ = writeln!(
        w,
        "      {{ id: \"subscriptions\", messages: [\"declare_subscriber\"], flows: [\"ingress\", \"egress\"], permission: \"allow\", key_exprs: {} }},",
        list(&[keys.all()])
    );
    let _ =
        writeln!(w, "      // The operator's device learns of the master's subscription to the force, nothing else.");
    let _ = writeln!(
        w,
        "      {{ id: \"force-subscription\", messages: [\"declare_subscriber\"], flows: [\"ingress\", \"egress\"], permission: \"allow\", key_exprs: {} }},",
        list(&[keys.operator_force()])
    );
    let _ = writeln!(w, "    ],");
    let _ = writeln!(w, "    subjects: [");
    for r in Role::ALL {
        let _ = writeln!(w, "      {{ id: \"{0}\", cert_common_names: [\"{0}\"] }},", r.name());
    }
    let _ = writeln!(w, "    ],");
    let _ = writeln!(w, "    policies: [");
    for r in [Role::Master, Role::Slave, Role::Emulator] {
        let _ = writeln!(
            w,
            "      {{ id: \"{0}\", rules: [\"{0}-puts\", \"own-puts\", \"subscriptions\", \"{0}-presence\", \"own-presence\", \"presence-queries\"], subjects: [\"{0}\"] }},",
            r.name()
        );
    }
    let _ = writeln!(
        w,
        "      {{ id: \"operator\", rules: [\"operator-puts\", \"force-subscription\", \"operator-presence\"], subjects: [\"operator\"] }},"
    );
    let _ = writeln!(w, "    ],");
    let _ = writeln!(w, "  }},");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn h(role: Role, host: &str, port: u16) -> Host {
        Host { role, host: host.into(), port }
    }

    #[test]
    fn hosts_parse_with_default_ports_ipv6_and_refuse_bad_items() {
        let hosts = parse_hosts("slave=192.0.2.20, master=m.example:9000,emulator=[2001:db8::1]:7000").unwrap();
        assert_eq!(
            hosts,
            vec![
                h(Role::Master, "m.example", 9000),
                h(Role::Slave, "192.0.2.20", 7447),
                h(Role::Emulator, "2001:db8::1", 7000)
            ]
        );
        assert_eq!(hosts[2].endpoint(Transport::Quic), "quic/[2001:db8::1]:7000");
        assert_eq!(hosts[1].endpoint(Transport::Tls), "tls/192.0.2.20:7447");
        let with_op = parse_hosts("master=a,slave=b,emulator=c,operator=::1").unwrap();
        assert_eq!(with_op[3], h(Role::Operator, "::1", 7447));
        for (bad, why) in [
            ("master=a,slave=b", "no host for the emulator"),
            ("master=a,slave=b,emulator=c,master=d", "master is given twice"),
            ("master=a,slave=b,emulator=c,boss=d", "the role must be one of"),
            ("master=a,slave=b,emulator", "expected ROLE=HOST[:PORT]"),
            ("master=a:0,slave=b,emulator=c", "the port must be in 1..=65535"),
            ("master=a:x,slave=b,emulator=c", "the port must be in"),
            ("master=,slave=b,emulator=c", "is not a host"),
            ("master=[::1,slave=b,emulator=c", "must close with"),
            ("master=a,slave=a,emulator=c", "master and slave are both at a:7447"),
        ] {
            let e = parse_hosts(bad).unwrap_err().to_string();
            assert!(e.contains(why), "{bad}: {e}");
        }
    }

    #[test]
    fn the_policy_table_gives_each_key_to_one_role() {
        let keys = Keys::new("r").unwrap();
        let owner = |key: &str| -> Vec<&str> {
            Role::ALL.into_iter().filter(|r| r.puts(&keys).iter().any(|k| k == key)).map(Role::name).collect()
        };
        // By hand: master m2s/tx, emulator both rx, slave s2m/tx, master the replies.
        assert_eq!(owner("teleop/r/m2s/tx"), ["master"]);
        assert_eq!(owner("teleop/r/m2s/rx"), ["emulator"]);
        assert_eq!(owner("teleop/r/s2m/rx"), ["emulator"]);
        assert_eq!(owner("teleop/r/s2m/tx"), ["slave"]);
        assert_eq!(owner("teleop/r/clock/reply"), ["master"]);
        assert_eq!(owner("teleop/r/clock/request"), ["slave", "emulator"]);
        assert_eq!(owner("teleop/r/control"), ["master", "slave", "emulator"]);
        assert_eq!(owner("teleop/r/operator/force"), ["operator"]);
    }

    #[test]
    fn every_role_config_loads_into_zenoh_with_its_endpoints_and_rules() {
        let hosts =
            parse_hosts("master=127.0.0.1:7449,slave=127.0.0.1:7448,emulator=127.0.0.1:7447,operator=127.0.0.1")
                .unwrap();
        let keys = Keys::pattern("*").unwrap();
        let files =
            Files { ca: Path::new("pki/ca.pem"), cert: Path::new("pki/x.pem"), key: Path::new("pki/x-key.pem") };
        for role in Role::ALL {
            let text = zenoh_config(role, &hosts, Transport::Quic, &keys, files);
            let c = zenoh::Config::from_json5(&text).unwrap_or_else(|e| panic!("{}: {e}\n{text}", role.name()));
            let get = |key: &str| c.get_json(key).unwrap();
            let expected_listen = match role {
                Role::Master => r#"["quic/127.0.0.1:7449"]"#,
                Role::Slave => r#"["quic/127.0.0.1:7448"]"#,
                Role::Emulator => r#"["quic/127.0.0.1:7447"]"#,
                Role::Operator => "[]",
            };
            let expected_connect = match role {
                Role::Master => r#"["quic/127.0.0.1:7448","quic/127.0.0.1:7447"]"#,
                Role::Slave => r#"["quic/127.0.0.1:7447"]"#,
                Role::Emulator => "[]",
                Role::Operator => r#"["quic/127.0.0.1:7449"]"#,
            };
            assert_eq!(get("listen/endpoints").replace(' ', ""), expected_listen.replace(' ', ""), "{text}");
            assert_eq!(get("connect/endpoints").replace(' ', ""), expected_connect, "{text}");
            assert_eq!(get("transport/link/tls/enable_mtls"), "true");
            let acl: serde_json::Value = serde_json::from_str(&get("access_control")).unwrap();
            assert_eq!(acl["enabled"], true);
            assert_eq!(acl["default_permission"], "deny");
            assert_eq!(acl["rules"].as_array().unwrap().len(), 13);
            assert_eq!(acl["subjects"][0]["cert_common_names"][0], "master");
            let own = acl["rules"].as_array().unwrap().iter().find(|r| r["id"] == "own-puts").unwrap();
            let own_keys: Vec<String> =
                own["key_exprs"].as_array().unwrap().iter().map(|k| k.as_str().unwrap().to_string()).collect();
            assert_eq!(own_keys, role.puts(&keys));
            assert_eq!(own["flows"][0], "egress");
            let rule = |id: &str| acl["rules"].as_array().unwrap().iter().find(|r| r["id"] == id).unwrap().clone();
            let presence = rule("own-presence");
            let name = role.name();
            let want = serde_json::json!([format!("teleop/*/live/{name}/*"), format!("teleop/*/status/{name}")]);
            assert_eq!((&presence["key_exprs"], &presence["flows"][0]), (&want, &serde_json::json!("egress")));
            assert_eq!(rule(&format!("{name}-presence"))["key_exprs"], want);
            assert_eq!(
                rule("presence-queries")["key_exprs"],
                serde_json::json!(["teleop/*/live/**", "teleop/*/status/*"])
            );
        }
    }
}
