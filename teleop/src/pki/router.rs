//! The router layout: every process a client of its site's Zenoh router (`zenohd`), the
//! routers linked to each other, every link mutual TLS. Pure text generation, like
//! [`super::policy`]. A router's configuration (JSON5 for `zenohd --config`) carries the
//! access control of the run, enforced by the router alone on each of its links: a client
//! is judged by the common name of its certificate (only the roles that are its clients
//! have a subject), another router by the router's. The rules are the policy table of
//! [`super::policy`]: a client of role R may put only on [`Role::puts`] and hears,
//! subscribes to and learns of subscribers only where its role does; a router link
//! carries only what the roles behind the other routers put and hear. A client's
//! configuration connects to its router and listens on nothing.

use super::hosts::{Host, RouterHost};
use super::policy::{list, tls_section, Files, Role, Transport};
use runtime::keys::Keys;
use std::fmt::Write;

/// Batches each link of the router layout queues for the real-time priority, routers and
/// clients alike: the most zenoh allows (its default is 2). A real-time sample is
/// express, so each takes a batch; a client's one link carries all its streams and a
/// router's links several clients', and two batches drop samples at every stall of a
/// few milliseconds (docs/src/guide/tls.md, "Through a secure router").
pub const REAL_TIME_QUEUE: usize = 16;

/// One allow rule of a router: `messages` in `flow` (as the router sees them: ingress
/// from the subject, egress to it) on `keys`; its id is `<subject>-<what>`.
struct Grant {
    what: &'static str,
    messages: &'static [&'static str],
    flow: &'static str,
    keys: Vec<String>,
}

/// The kinds of rule, in the order of [`grants`], with what each allows.
const GRANTS_EXPLAINED: [(&str, &str); 10] = [
    ("puts", "put, from the subject: what its role publishes"),
    ("hears", "put, to the subject: what its role subscribes to"),
    ("subscribes", "declare_subscriber, from the subject: the same keys"),
    ("learns", "declare_subscriber, to the subject: who listens to what it puts"),
    ("presence", "liveliness_token and declare_queryable, from the subject: its role's token and status"),
    ("answers", "query, to the subject: queries of the run's statuses (its queryable takes those of its own)"),
    ("replies", "reply, from the subject: its status"),
    ("sees", "liveliness_token and declare_queryable, to the subject: the run's tokens and statuses"),
    ("asks", "liveliness_query, declare_liveliness_subscriber and query, from the subject: the same"),
    ("told", "reply, to the subject: the answers to those"),
];

/// What a client of `role` may do through its router, rule by rule (see
/// [`GRANTS_EXPLAINED`]); a rule with no keys is left out of the file.
fn grants(role: Role, keys: &Keys) -> [Grant; 10] {
    let g = |what, messages, flow, keys| Grant { what, messages, flow, keys };
    // A role with a presence answers the statuses' queries; the watcher has none.
    let (asked, status) = match role.presence(keys).is_empty() {
        true => (vec![], vec![]),
        false => (vec![keys.statuses()], vec![keys.status(role.name())]),
    };
    let watched = if role.watches() { vec![keys.live_tokens(), keys.statuses()] } else { vec![] };
    [
        g("puts", &["put"], "ingress", role.puts(keys)),
        g("hears", &["put"], "egress", role.hears(keys)),
        g("subscribes", &["declare_subscriber"], "ingress", role.hears(keys)),
        g("learns", &["declare_subscriber"], "egress", role.puts(keys)),
        g("presence", &["liveliness_token", "declare_queryable"], "ingress", role.presence(keys)),
        // A query's key is `status/*` (`teleop ls`): a rule on `status/<role>` would not include it.
        g("answers", &["query"], "egress", asked),
        g("replies", &["reply"], "ingress", status),
        g("sees", &["liveliness_token", "declare_queryable"], "egress", watched.clone()),
        g("asks", &["liveliness_query", "declare_liveliness_subscriber", "query"], "ingress", watched.clone()),
        g("told", &["reply"], "egress", watched),
    ]
}

/// What another router may do on its link: each of [`grants`] for the roles that are not
/// this router's clients, joined (messages between two routers are those roles' traffic,
/// whichever router relays them).
fn link_grants(elsewhere: &[Role], keys: &Keys) -> Vec<Grant> {
    let mut joined: Vec<Grant> = grants(Role::Master, keys).into_iter().map(|g| Grant { keys: vec![], ..g }).collect();
    for &role in elsewhere {
        for (all, g) in joined.iter_mut().zip(grants(role, keys)) {
            for k in g.keys {
                if !all.keys.contains(&k) {
                    all.keys.push(k);
                }
            }
        }
    }
    joined
}

/// The configuration of the router `at` of `routers` (given in this order; each connects
/// to those before it) for the processes `hosts`, on `transport`, with the access control
/// of the run `keys` and the TLS files `files` (`files.cert` its own certificate).
pub fn router_config(
    at: &RouterHost,
    routers: &[RouterHost],
    hosts: &[Host],
    transport: Transport,
    keys: &Keys,
    files: Files<'_>,
) -> String {
    let before: Vec<String> = routers.iter().take_while(|r| r.name != at.name).map(|r| r.endpoint(transport)).collect();
    let clients: Vec<Role> = hosts.iter().filter(|h| h.router.as_deref() == Some(&at.name)).map(|h| h.role).collect();
    let mut s = String::new();
    let w = &mut s;
    let _ = writeln!(
        w,
        "// The router `{}` of run `{}`: written by `teleop pki` (see the book, \"TLS, mutual TLS and access control\").",
        at.name,
        keys.run()
    );
    let names: Vec<&str> = clients.iter().map(|r| r.name()).collect();
    let _ = writeln!(w, "// Start it with `zenohd --config FILE`; its clients: {}.", names.join(", "));
    let _ = writeln!(w, "{{");
    let _ = writeln!(w, "  mode: \"router\",");
    let _ = writeln!(w, "  // Explicit endpoints only: clients and routers are named, not discovered.");
    let _ = writeln!(w, "  scouting: {{ multicast: {{ enabled: false }} }},");
    let _ = writeln!(w, "  listen: {{ endpoints: {} }},", list(&[at.endpoint(transport)]));
    let _ = writeln!(w, "  // The routers given before this one (each pair of routers is linked once).");
    let _ = writeln!(w, "  connect: {{ endpoints: {} }},", list(&before));
    s += &tls_section(files, true, Some(REAL_TIME_QUEUE));
    s += &router_access_control(at, routers, hosts, keys);
    s += "}\n";
    s
}

/// The `access_control` section of the router `at`.
fn router_access_control(at: &RouterHost, routers: &[RouterHost], hosts: &[Host], keys: &Keys) -> String {
    let clients: Vec<Role> = hosts.iter().filter(|h| h.router.as_deref() == Some(&at.name)).map(|h| h.role).collect();
    let elsewhere: Vec<Role> = hosts.iter().map(|h| h.role).filter(|r| !clients.contains(r)).collect();
    let others: Vec<&RouterHost> = routers.iter().filter(|r| r.name != at.name).collect();
    // (subject id, common names, rules): the clients by role, then the other routers.
    let mut subjects: Vec<(String, Vec<String>, Vec<Grant>)> = clients
        .iter()
        .map(|&r| (r.name().to_string(), vec![r.name().to_string()], grants(r, keys).into_iter().collect()))
        .collect();
    if !others.is_empty() && !elsewhere.is_empty() {
        let names = others.iter().map(|r| r.name.clone()).collect();
        subjects.push(("routers".to_string(), names, link_grants(&elsewhere, keys)));
    }
    for (_, _, rules) in &mut subjects {
        rules.retain(|g| !g.keys.is_empty());
    }

    let mut s = String::new();
    let w = &mut s;
    let _ = writeln!(w, "  // Who may publish and hear where, judged on each link by the common name of the");
    let _ = writeln!(w, "  // certificate at its other end; whatever no rule allows is denied, both ways.");
    let _ = writeln!(w, "  access_control: {{");
    let _ = writeln!(w, "    enabled: true,");
    let _ = writeln!(w, "    default_permission: \"deny\",");
    let _ = writeln!(w, "    // Rule <subject>-<kind>, the kinds:");
    for (what, means) in GRANTS_EXPLAINED {
        let _ = writeln!(w, "    //   {what}: {means};");
    }
    let _ = writeln!(w, "    // for the routers, those of the roles that are clients of other routers, joined.");
    let _ = writeln!(w, "    rules: [");
    for (id, _, rules) in &subjects {
        for g in rules {
            let messages: Vec<String> = g.messages.iter().map(|m| m.to_string()).collect();
            let _ = writeln!(
                w,
                "      {{ id: \"{id}-{}\", messages: {}, flows: [\"{}\"], permission: \"allow\", key_exprs: {} }},",
                g.what,
                list(&messages),
                g.flow,
                list(&g.keys)
            );
        }
    }
    let _ = writeln!(w, "    ],");
    let _ = writeln!(w, "    subjects: [");
    for (id, names, _) in &subjects {
        let _ = writeln!(w, "      {{ id: \"{id}\", cert_common_names: {} }},", list(names));
    }
    let _ = writeln!(w, "    ],");
    let _ = writeln!(w, "    policies: [");
    for (id, _, rules) in &subjects {
        let ids: Vec<String> = rules.iter().map(|g| format!("{id}-{}", g.what)).collect();
        let _ = writeln!(w, "      {{ id: \"{id}\", rules: {}, subjects: [\"{id}\"] }},", list(&ids));
    }
    let _ = writeln!(w, "    ],");
    let _ = writeln!(w, "  }},");
    s
}

/// The configuration of `host`'s process, a client of `router`: no listener, no access
/// control of its own (the router enforces it), mutual TLS with `files`.
pub fn client_config(host: &Host, router: &RouterHost, transport: Transport, keys: &Keys, files: Files<'_>) -> String {
    let mut s = String::new();
    let w = &mut s;
    let _ = writeln!(
        w,
        "// The {} of run `{}`, a client of the router `{}`: written by `teleop pki` (see the book, \"TLS, mutual TLS and access control\").",
        host.role.name(),
        keys.run(),
        router.name
    );
    let _ = writeln!(w, "// Give it to the process with --zenoh-config, once its router is up.");
    let _ = writeln!(w, "{{");
    let _ = writeln!(w, "  mode: \"client\",");
    let _ = writeln!(w, "  scouting: {{ multicast: {{ enabled: false }} }},");
    let _ = writeln!(w, "  listen: {{ endpoints: [] }},");
    let _ = writeln!(w, "  connect: {{ endpoints: {} }},", list(&[router.endpoint(transport)]));
    s += &tls_section(files, false, Some(REAL_TIME_QUEUE));
    s += "  // No access control here: the router enforces the run's.\n";
    s += "}\n";
    s
}

#[cfg(test)]
mod tests {
    use super::super::hosts::{parse_hosts, parse_routers};
    use super::*;
    use std::path::Path;
    use zenoh::Wait;

    fn layout() -> (Vec<RouterHost>, Vec<Host>) {
        let routers = parse_routers(&["desk=127.0.0.1:7501".to_string(), "lab=127.0.0.1:7502".to_string()]).unwrap();
        let hosts = parse_hosts("master=127.0.0.1@desk,slave=127.0.0.1@lab,emulator=127.0.0.1@lab", &routers).unwrap();
        (routers, hosts)
    }

    fn files() -> Files<'static> {
        Files { ca: Path::new("pki/ca.pem"), cert: Path::new("pki/x.pem"), key: Path::new("pki/x-key.pem") }
    }

    fn acl(text: &str) -> serde_json::Value {
        let c = zenoh::Config::from_json5(text).unwrap_or_else(|e| panic!("{e}\n{text}"));
        serde_json::from_str(&c.get_json("access_control").unwrap()).unwrap()
    }

    /// The key expressions of the rule `id`, under `teleop/r/`.
    fn rule(acl: &serde_json::Value, id: &str) -> Vec<String> {
        let r = acl["rules"].as_array().unwrap().iter().find(|r| r["id"] == id);
        let keys = r.unwrap_or_else(|| panic!("no rule {id}"))["key_exprs"].as_array().unwrap();
        keys.iter().map(|k| k.as_str().unwrap().strip_prefix("teleop/r/").unwrap().to_string()).collect()
    }

    /// A watcher, a client of desk: it may list the run's tokens and ask its statuses,
    /// and be told; nothing else (no put, no subscription, no token of its own).
    #[test]
    fn a_watcher_may_only_watch() {
        let (routers, _) = layout();
        let spec = "master=127.0.0.1@desk,slave=127.0.0.1@lab,emulator=127.0.0.1@lab,watcher=127.0.0.1@desk";
        let hosts = parse_hosts(spec, &routers).unwrap();
        let keys = Keys::new("r").unwrap();
        let desk = acl(&router_config(&routers[0], &routers, &hosts, Transport::Quic, &keys, files()));
        let ids: Vec<&str> = desk["rules"].as_array().unwrap().iter().map(|r| r["id"].as_str().unwrap()).collect();
        let watcher: Vec<&str> = ids.iter().copied().filter(|id| id.starts_with("watcher-")).collect();
        assert_eq!(watcher, ["watcher-sees", "watcher-asks", "watcher-told"]);
        for id in watcher {
            assert_eq!(rule(&desk, id), ["live/**", "status/*"], "{id}");
        }
        let policy = desk["policies"].as_array().unwrap().iter().find(|p| p["id"] == "watcher").unwrap();
        assert_eq!(policy["subjects"], serde_json::json!(["watcher"]));
    }

    #[test]
    fn each_router_has_subjects_for_its_own_clients_and_the_other_router() {
        let (routers, hosts) = layout();
        let keys = Keys::new("r").unwrap();
        let lab = acl(&router_config(&routers[1], &routers, &hosts, Transport::Quic, &keys, files()));
        let desk = acl(&router_config(&routers[0], &routers, &hosts, Transport::Quic, &keys, files()));
        let subjects = |a: &serde_json::Value| -> Vec<(String, String)> {
            let s = a["subjects"].as_array().unwrap();
            s.iter().map(|s| (s["id"].to_string(), s["cert_common_names"].to_string())).collect()
        };
        let pair = |id: &str, cn: &str| (format!("\"{id}\""), format!("[\"{cn}\"]"));
        assert_eq!(subjects(&lab), [pair("slave", "slave"), pair("emulator", "emulator"), pair("routers", "desk")]);
        assert_eq!(subjects(&desk), [pair("master", "master"), pair("routers", "lab")]);
        assert_eq!((lab["enabled"].clone(), lab["default_permission"].clone()), (true.into(), "deny".into()));
        // By hand, from the table in docs/src/guide/tls.md: what the slave puts and hears.
        assert_eq!(rule(&lab, "slave-puts"), ["s2m/tx", "clock/request", "control"]);
        assert_eq!(rule(&lab, "slave-hears"), ["m2s/rx", "m2s/tx", "clock/reply", "control"]);
        assert_eq!(rule(&lab, "slave-subscribes"), rule(&lab, "slave-hears"));
        assert_eq!(rule(&lab, "slave-learns"), rule(&lab, "slave-puts"));
        assert_eq!(rule(&lab, "slave-presence"), ["live/slave/*", "status/slave"]);
        assert_eq!(rule(&lab, "slave-asks"), ["live/**", "status/*"]);
        assert_eq!(rule(&lab, "emulator-puts"), ["m2s/rx", "s2m/rx", "clock/request", "control"]);
        // The link to desk carries the master's traffic; the link to lab the others'.
        assert_eq!(rule(&lab, "routers-puts"), ["m2s/tx", "clock/reply", "control"]);
        assert_eq!(rule(&lab, "routers-hears"), ["s2m/rx", "s2m/tx", "clock/request", "control", "operator/force"]);
        assert_eq!(rule(&desk, "routers-puts"), ["s2m/tx", "clock/request", "control", "m2s/rx", "s2m/rx"]);
        assert_eq!(
            rule(&desk, "routers-presence"),
            ["live/slave/*", "status/slave", "live/emulator/*", "status/emulator"]
        );
        assert_eq!(rule(&desk, "routers-replies"), ["status/slave", "status/emulator"]);
        assert_eq!(rule(&desk, "master-answers"), ["status/*"]);
        // Every rule is an allow rule of one flow, and every policy names existing rules.
        let ids: Vec<&str> = desk["rules"].as_array().unwrap().iter().map(|r| r["id"].as_str().unwrap()).collect();
        for r in desk["rules"].as_array().unwrap() {
            assert_eq!((r["permission"].as_str(), r["flows"].as_array().unwrap().len()), (Some("allow"), 1), "{r}");
        }
        for p in desk["policies"].as_array().unwrap() {
            assert!(p["rules"].as_array().unwrap().iter().all(|r| ids.contains(&r.as_str().unwrap())), "{p}");
        }
    }

    #[test]
    fn routers_link_once_and_clients_only_connect() {
        let (routers, hosts) = layout();
        let keys = Keys::pattern("*").unwrap();
        let get = |text: &str, key: &str| zenoh::Config::from_json5(text).unwrap().get_json(key).unwrap();
        let desk = router_config(&routers[0], &routers, &hosts, Transport::Tls, &keys, files());
        let lab = router_config(&routers[1], &routers, &hosts, Transport::Tls, &keys, files());
        assert_eq!(get(&desk, "mode"), "\"router\"");
        assert_eq!(get(&desk, "listen/endpoints"), r#"["tls/127.0.0.1:7501"]"#);
        assert_eq!(get(&desk, "connect/endpoints"), "[]");
        assert_eq!(get(&lab, "connect/endpoints"), r#"["tls/127.0.0.1:7501"]"#);
        assert_eq!(get(&lab, "transport/link/tls/listen_certificate"), "\"pki/x.pem\"");
        let master = client_config(&hosts[0], &routers[0], Transport::Tls, &keys, files());
        assert_eq!(get(&master, "mode"), "\"client\"");
        assert_eq!(get(&master, "listen/endpoints"), "[]");
        assert_eq!(get(&master, "connect/endpoints"), r#"["tls/127.0.0.1:7501"]"#);
        assert_eq!(get(&master, "transport/link/tls/enable_mtls"), "true");
        assert_eq!(get(&master, "transport/link/tls/listen_certificate"), "null");
        assert_eq!(get(&master, "access_control/enabled"), "false");
        for text in [&desk, &lab, &master] {
            assert_eq!(get(text, "transport/link/tx/queue/size/real_time"), "16");
        }
        // `*` for every run: the rules hold a wildcard chunk.
        let lab = acl(&lab);
        assert_eq!(lab["rules"][0]["id"], "slave-puts");
        assert_eq!(lab["rules"][0]["key_exprs"][0], "teleop/*/s2m/tx");
    }

    #[test]
    fn zenoh_accepts_every_router_access_control_as_written() {
        // One router, all three roles and the operator its clients; then each of two.
        let one = parse_routers(&["edge=127.0.0.1:7600".to_string()]).unwrap();
        let all = parse_hosts("master=a,slave=b,emulator=c,operator=d", &one).unwrap();
        let (two, hosts) = layout();
        let keys = Keys::new("r").unwrap();
        for (at, routers, hosts) in [(&one[0], &one, &all), (&two[0], &two, &hosts), (&two[1], &two, &hosts)] {
            let text = router_config(at, routers, hosts, Transport::Quic, &keys, files());
            let mut c = zenoh::Config::from_json5(&text).unwrap();
            // No link: the session only builds its access control from the file.
            c.insert_json5("listen/endpoints", "[]").unwrap();
            c.insert_json5("connect/endpoints", "[]").unwrap();
            let session = zenoh::open(c).wait().unwrap_or_else(|e| panic!("{}: {e}\n{text}", at.name));
            session.close().wait().unwrap();
        }
    }
}
