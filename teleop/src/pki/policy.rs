//! Who may publish where, and each role's Zenoh configuration in the peer layout: pure
//! text generation, no file and no key. The policy is one table, [`Role::puts`]: the keys
//! a role publishes on ([`Role::hears`], [`Role::tokens`] and [`Role::sees`] complete it
//! for the routers, [`super::router`]). In the peer layout every process carries the same rules and enforces them on what it accepts from each
//! link (ingress), by the common name of the certificate the peer showed on that link; it
//! sends only its own keys, and only to the three roles of the run (egress). Zenoh
//! applies the rules per link, to the neighbour at the other end, so the rules assume
//! what the layout gives: every process connected directly to the processes it hears.

use super::hosts::Host;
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
    /// A read-only observer (`teleop ls`, an operations centre's screen); optional: it
    /// lists the run's liveliness tokens and asks its statuses, and publishes, declares
    /// and hears nothing else.
    Watcher,
}

impl Role {
    pub const ALL: [Role; 5] = [Role::Master, Role::Slave, Role::Emulator, Role::Operator, Role::Watcher];

    /// The certificate's common name and the stem of the role's files.
    pub fn name(self) -> &'static str {
        match self {
            Role::Master => "master",
            Role::Slave => "slave",
            Role::Emulator => "emulator",
            Role::Operator => "operator",
            Role::Watcher => "watcher",
        }
    }

    pub fn parse(name: &str) -> Option<Role> {
        Role::ALL.into_iter().find(|r| r.name() == name)
    }

    /// The keys only this role may put on. The master: its samples, the clock replies
    /// and the control key; the slave: its samples, clock requests, control; the
    /// emulator: what it forwards to both receivers, clock requests, control; the
    /// operator: the external force; the watcher nothing. Nobody else may put anything.
    pub fn puts(self, keys: &Keys) -> Vec<String> {
        match self {
            Role::Master => vec![keys.tx(Direction::M2s), keys.clock_reply(), keys.control()],
            Role::Slave => vec![keys.tx(Direction::S2m), keys.clock_request(), keys.control()],
            Role::Emulator => {
                vec![keys.rx(Direction::M2s), keys.rx(Direction::S2m), keys.clock_request(), keys.control()]
            }
            Role::Operator => vec![keys.operator_force()],
            Role::Watcher => vec![],
        }
    }

    /// The keys of the role's presence (`runtime::presence`): its liveliness token,
    /// whatever its scheme, and its status queryable; only this role may declare them.
    /// The watcher declares none.
    pub fn presence(self, keys: &Keys) -> Vec<String> {
        match self {
            Role::Watcher => vec![],
            _ => vec![keys.live_token(self.name(), "*"), keys.status(self.name())],
        }
    }

    /// The keys this role subscribes to, the only ones a router delivers to it: the
    /// master the slave's samples (forwarded, or direct with `--direct`), the clock
    /// requests, control and the external force; the slave the master's samples, the
    /// clock replies and control; the emulator both senders' samples, the clock replies
    /// and control; the operator's device and the watcher nothing.
    pub fn hears(self, keys: &Keys) -> Vec<String> {
        match self {
            Role::Master => vec![
                keys.rx(Direction::S2m),
                keys.tx(Direction::S2m),
                keys.clock_request(),
                keys.control(),
                keys.operator_force(),
            ],
            Role::Slave => vec![keys.rx(Direction::M2s), keys.tx(Direction::M2s), keys.clock_reply(), keys.control()],
            Role::Emulator => {
                vec![keys.tx(Direction::M2s), keys.tx(Direction::S2m), keys.clock_reply(), keys.control()]
            }
            Role::Operator | Role::Watcher => vec![],
        }
    }

    /// Whether this role may watch the run's presence (list its liveliness tokens and
    /// query its statuses): master, slave, emulator and the watcher; the operator's
    /// device only announces its own.
    pub fn watches(self) -> bool {
        self != Role::Operator
    }

    /// Whether the role opens a listener (the operator's device and the watcher only
    /// connect).
    pub fn listens(self) -> bool {
        !matches!(self, Role::Operator | Role::Watcher)
    }

    /// The roles this one connects to: the slave to the emulator, the master to both,
    /// the operator's device to the master (docs/src/guide/two-hosts.md, plus the
    /// device), the watcher to the three, whose tokens a peer does not pass on.
    pub fn connects_to(self) -> &'static [Role] {
        match self {
            Role::Emulator => &[],
            Role::Slave => &[Role::Emulator],
            Role::Master => &[Role::Slave, Role::Emulator],
            Role::Operator => &[Role::Master],
            Role::Watcher => &[Role::Master, Role::Slave, Role::Emulator],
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

/// The files a role's configuration names.
#[derive(Debug, Clone, Copy)]
pub struct Files<'a> {
    pub ca: &'a Path,
    pub cert: &'a Path,
    pub key: &'a Path,
}

pub(super) fn quoted(s: &str) -> String {
    serde_json::to_string(s).expect("a string serialises")
}

pub(super) fn list(items: &[String]) -> String {
    format!("[{}]", items.iter().map(|s| quoted(s)).collect::<Vec<_>>().join(", "))
}

pub(super) fn path(p: &Path) -> String {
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
    s += &tls_section(files, true, None);
    s += &access_control(role, keys);
    s += "}\n";
    s
}

/// The `transport` section: mutual TLS with `files`, for the links this process opens
/// and, if it `listens`, for those it accepts; with `real_time_queue`, that many batches
/// queued per link for the real-time priority instead of zenoh's default.
pub(super) fn tls_section(files: Files<'_>, listens: bool, real_time_queue: Option<usize>) -> String {
    let mut s = String::new();
    let w = &mut s;
    let _ = writeln!(w, "  transport: {{");
    let _ = writeln!(w, "    link: {{");
    if let Some(batches) = real_time_queue {
        let _ =
            writeln!(w, "      // Each real-time sample is sent at once, in a batch of its own: queue more of them.");
        let _ = writeln!(w, "      tx: {{ queue: {{ size: {{ real_time: {batches} }} }} }},");
    }
    let _ = writeln!(w, "      // Read by both the tls/ and the quic/ links.");
    let _ = writeln!(w, "      tls: {{");
    let _ = writeln!(w, "        root_ca_certificate: {}, // trust only this CA", path(files.ca));
    if listens {
        let _ = writeln!(w, "        listen_certificate: {}, // shown to peers that connect here", path(files.cert));
        let _ = writeln!(w, "        listen_private_key: {},", path(files.key));
    }
    let _ = writeln!(w, "        connect_certificate: {}, // shown when this process connects", path(files.cert));
    let _ = writeln!(w, "        connect_private_key: {},", path(files.key));
    let _ = writeln!(w, "        enable_mtls: true, // require and show client certificates");
    let _ = writeln!(w, "        verify_name_on_connect: true, // the peer's certificate must name its address");
    let _ = writeln!(w, "      }},");
    let _ = writeln!(w, "    }},");
    let _ = writeln!(w, "  }},");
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
    for r in Role::ALL.into_iter().filter(|r| !r.puts(keys).is_empty()) {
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
    if !role.puts(keys).is_empty() {
        let _ = writeln!(
            w,
            "      {{ id: \"own-puts\", messages: [\"put\"], flows: [\"egress\"], permission: \"allow\", key_exprs: {} }},",
            list(&role.puts(keys))
        );
    }
    let _ = writeln!(w, "      // Each role's liveliness token and status queryable, from a link to that role; this");
    let _ = writeln!(w, "      // process's own, to master, slave and emulator; asking for them, within the run.");
    for r in Role::ALL.into_iter().filter(|r| !r.presence(keys).is_empty()) {
        let _ = writeln!(
            w,
            "      {{ id: \"{}-presence\", messages: [\"liveliness_token\", \"declare_queryable\"], flows: [\"ingress\"], permission: \"allow\", key_exprs: {} }},",
            r.name(),
            list(&r.presence(keys))
        );
    }
    if !role.presence(keys).is_empty() {
        let _ = writeln!(
            w,
            "      {{ id: \"own-presence\", messages: [\"liveliness_token\", \"declare_queryable\"], flows: [\"egress\"], permission: \"allow\", key_exprs: {} }},",
            list(&role.presence(keys))
        );
    }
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
    // A policy names only the rules this file has (a role without keys of a kind has no
    // rule of it).
    let has = |id: &str| match id.split_once('-') {
        Some(("own", "puts")) => !role.puts(keys).is_empty(),
        Some(("own", "presence")) => !role.presence(keys).is_empty(),
        Some((r, "puts")) => Role::parse(r).is_some_and(|r| !r.puts(keys).is_empty()),
        Some((r, "presence")) => Role::parse(r).is_some_and(|r| !r.presence(keys).is_empty()),
        _ => true,
    };
    for r in Role::ALL {
        let name = r.name();
        let rules: Vec<String> = match r {
            Role::Master | Role::Slave | Role::Emulator => vec![
                format!("{name}-puts"),
                "own-puts".into(),
                "subscriptions".into(),
                format!("{name}-presence"),
                "own-presence".into(),
                "presence-queries".into(),
            ],
            Role::Operator => vec!["operator-puts".into(), "force-subscription".into(), "operator-presence".into()],
            Role::Watcher => vec!["own-presence".into(), "presence-queries".into()],
        };
        let rules: Vec<String> = rules.into_iter().filter(|id| has(id)).collect();
        let _ = writeln!(w, "      {{ id: \"{name}\", rules: {}, subjects: [\"{name}\"] }},", list(&rules));
    }
    let _ = writeln!(w, "    ],");
    let _ = writeln!(w, "  }},");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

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
        let hosts = super::super::hosts::parse_hosts(
            "master=127.0.0.1:7449,slave=127.0.0.1:7448,emulator=127.0.0.1:7447,operator=127.0.0.1,watcher=127.0.0.1",
            &[],
        )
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
                Role::Operator | Role::Watcher => "[]",
            };
            let expected_connect = match role {
                Role::Master => r#"["quic/127.0.0.1:7448","quic/127.0.0.1:7447"]"#,
                Role::Slave => r#"["quic/127.0.0.1:7447"]"#,
                Role::Emulator => "[]",
                Role::Operator => r#"["quic/127.0.0.1:7449"]"#,
                Role::Watcher => r#"["quic/127.0.0.1:7449","quic/127.0.0.1:7448","quic/127.0.0.1:7447"]"#,
            };
            assert_eq!(get("listen/endpoints").replace(' ', ""), expected_listen.replace(' ', ""), "{text}");
            assert_eq!(get("connect/endpoints").replace(' ', ""), expected_connect, "{text}");
            assert_eq!(get("transport/link/tls/enable_mtls"), "true");
            let acl: serde_json::Value = serde_json::from_str(&get("access_control")).unwrap();
            assert_eq!(acl["enabled"], true);
            assert_eq!(acl["default_permission"], "deny");
            // Puts and presence of the four roles that have them, this process's own (not
            // the watcher's: it has neither), the queries, subscriptions and the force's.
            let rules = acl["rules"].as_array().unwrap();
            assert_eq!(rules.len(), if role == Role::Watcher { 11 } else { 13 });
            assert_eq!(acl["subjects"][0]["cert_common_names"][0], "master");
            let find = |id: &str| rules.iter().find(|r| r["id"] == id).cloned();
            let name = role.name();
            match (find("own-puts"), find("own-presence")) {
                (Some(own), Some(presence)) => {
                    let own_keys: Vec<String> =
                        own["key_exprs"].as_array().unwrap().iter().map(|k| k.as_str().unwrap().to_string()).collect();
                    assert_eq!(own_keys, role.puts(&keys));
                    assert_eq!(own["flows"][0], "egress");
                    let want =
                        serde_json::json!([format!("teleop/*/live/{name}/*"), format!("teleop/*/status/{name}")]);
                    assert_eq!((&presence["key_exprs"], &presence["flows"][0]), (&want, &serde_json::json!("egress")));
                    assert_eq!(find(&format!("{name}-presence")).unwrap()["key_exprs"], want);
                }
                (None, None) => assert_eq!(role, Role::Watcher),
                other => panic!("{name}: {other:?}"),
            }
            // Every rule a policy names is in the file.
            for policy in acl["policies"].as_array().unwrap() {
                for id in policy["rules"].as_array().unwrap() {
                    assert!(find(id.as_str().unwrap()).is_some(), "{name}: {policy} names no rule {id}");
                }
            }
            let watcher = acl["policies"].as_array().unwrap().iter().find(|p| p["id"] == "watcher").unwrap();
            let watcher_rules =
                if role == Role::Watcher { vec!["presence-queries"] } else { vec!["own-presence", "presence-queries"] };
            assert_eq!(watcher["rules"], serde_json::json!(watcher_rules), "{name}");
            let rule = |id: &str| find(id).unwrap();
            assert_eq!(
                rule("presence-queries")["key_exprs"],
                serde_json::json!(["teleop/*/live/**", "teleop/*/status/*"])
            );
        }
    }
}
