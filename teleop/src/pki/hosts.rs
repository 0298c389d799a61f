//! Where the processes of a secure run are: `--router NAME=HOST[:PORT]` names each Zenoh
//! router and its address, `--hosts ROLE=HOST[:PORT]` each role's host and, with routers,
//! `ROLE=HOST[@ROUTER]` the router it is a client of. Parsing only; what the files say
//! is [`super::policy`] (peers) and [`super::router`] (routers).

use super::policy::{Role, Transport};

/// Where a role is: its certificate names `host`; in the peer layout its peers connect
/// to `host:port`, in the router layout it is a client of `router` and `port` is unused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Host {
    pub role: Role,
    pub host: String,
    pub port: u16,
    /// The name of the router it is a client of (the router layout only).
    pub router: Option<String>,
}

/// The port when `--hosts` or `--router` gives none: Zenoh's.
pub const DEFAULT_PORT: u16 = 7447;

/// `scheme/host:port`, an IPv6 address in brackets.
fn endpoint(transport: Transport, host: &str, port: u16) -> String {
    let host = if host.contains(':') { format!("[{host}]") } else { host.to_string() };
    format!("{}/{host}:{port}", transport.scheme())
}

impl Host {
    pub fn endpoint(&self, transport: Transport) -> String {
        endpoint(transport, &self.host, self.port)
    }
}

/// A Zenoh router (`zenohd`) of the router layout: `name` is the common name of its
/// certificate and the stem of its files; it listens on `host:port`, which its
/// certificate names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RouterHost {
    pub name: String,
    pub host: String,
    pub port: u16,
}

impl RouterHost {
    pub fn endpoint(&self, transport: Transport) -> String {
        endpoint(transport, &self.host, self.port)
    }
}

/// A `--hosts` value that is refused: what is wrong, with which item or role.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum HostsError {
    #[error("expected ROLE=HOST[:PORT], got `{0}`")]
    Item(String),
    #[error("`{item}`: the role must be one of master, slave, emulator, operator, watcher, got `{role}`")]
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
    /// `@ROUTER` names no `--router`.
    #[error("`{item}`: no --router is named `{router}`")]
    UnknownRouter { item: String, router: String },
    /// Several routers, and the item does not say which one is its.
    #[error("`{0}`: name its router, ROLE=HOST@ROUTER (with several --router each process names its own)")]
    WhichRouter(String),
    /// A port on a client of a router, which listens on none.
    #[error("`{0}`: a client of a router listens on no port: give ROLE=HOST[@ROUTER]")]
    ClientPort(String),
}

/// A `--router` value that is refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RouterError {
    #[error("expected NAME=HOST[:PORT], got `{0}`")]
    Item(String),
    /// The name cannot be a certificate's common name and a file's stem beside the roles'.
    #[error(
        "`{0}`: a router's name is letters, digits, `-` and `_`, not a role's name, not `ca` \
         and not ending in `-key` (its files are NAME.pem, NAME-key.pem, NAME.json5)"
    )]
    Name(String),
    #[error("the router `{0}` is given twice")]
    Twice(String),
    #[error("`{item}`: {why}")]
    Address { item: String, why: String },
    #[error("the routers `{first}` and `{second}` are both at {host}:{port}")]
    SameAddress { first: String, second: String, host: String, port: u16 },
}

/// Parses the `--router NAME=HOST[:PORT]` values, in their order: distinct names and
/// addresses.
pub fn parse_routers(items: &[String]) -> Result<Vec<RouterHost>, RouterError> {
    let mut routers: Vec<RouterHost> = Vec::new();
    for item in items.iter().map(|i| i.trim()) {
        let (name, addr) = item.split_once('=').ok_or_else(|| RouterError::Item(item.to_string()))?;
        let name = name.trim();
        let bad_name = name.is_empty()
            || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
            || Role::parse(name).is_some()
            || name == "ca"
            || name.ends_with("-key");
        if bad_name {
            return Err(RouterError::Name(name.to_string()));
        }
        if routers.iter().any(|r| r.name == name) {
            return Err(RouterError::Twice(name.to_string()));
        }
        let (host, port) =
            split_host_port(addr.trim()).map_err(|why| RouterError::Address { item: item.to_string(), why })?;
        let port = port.unwrap_or(DEFAULT_PORT);
        if let Some(other) = routers.iter().find(|r| r.host == host && r.port == port) {
            return Err(RouterError::SameAddress { first: other.name.clone(), second: name.to_string(), host, port });
        }
        routers.push(RouterHost { name: name.to_string(), host, port });
    }
    Ok(routers)
}

/// Parses `ROLE=HOST[:PORT],...` (an IPv6 address in brackets when a port follows):
/// master, slave and emulator once each, the operator and the watcher at most once. With `routers`
/// (the router layout) an item is `ROLE=HOST[@ROUTER]`: no port, and the router it is a
/// client of, which may go unsaid when there is only one.
pub fn parse_hosts(spec: &str, routers: &[RouterHost]) -> Result<Vec<Host>, HostsError> {
    let mut hosts: Vec<Host> = Vec::new();
    for item in spec.split(',').map(str::trim) {
        let (role, addr) = item.split_once('=').ok_or_else(|| HostsError::Item(item.to_string()))?;
        let role = Role::parse(role.trim())
            .ok_or_else(|| HostsError::Role { item: item.to_string(), role: role.trim().to_string() })?;
        if hosts.iter().any(|h| h.role == role) {
            return Err(HostsError::Twice(role));
        }
        let (addr, router) = match addr.rsplit_once('@') {
            Some((addr, router)) => (addr, Some(router.trim())),
            None => (addr, None),
        };
        let (host, port) =
            split_host_port(addr.trim()).map_err(|why| HostsError::Address { item: item.to_string(), why })?;
        let router = match (router, routers) {
            (Some(name), _) if !routers.iter().any(|r| r.name == name) => {
                return Err(HostsError::UnknownRouter { item: item.to_string(), router: name.to_string() })
            }
            (Some(name), _) => Some(name.to_string()),
            (None, []) => None,
            (None, [only]) => Some(only.name.clone()),
            (None, _) => return Err(HostsError::WhichRouter(item.to_string())),
        };
        if router.is_some() && port.is_some() {
            return Err(HostsError::ClientPort(item.to_string()));
        }
        let port = port.unwrap_or(DEFAULT_PORT);
        // Two listeners on one address cannot be (the operator's device and the watcher
        // only connect, and a router's clients listen on nothing).
        let listens = |h: &Host| h.role.listens() && h.router.is_none();
        let this = Host { role, host, port, router };
        if let Some(other) =
            hosts.iter().find(|h| h.host == this.host && h.port == this.port && listens(h) && listens(&this))
        {
            return Err(HostsError::SameAddress { first: other.role, second: role, host: this.host, port });
        }
        hosts.push(this);
    }
    for role in [Role::Master, Role::Slave, Role::Emulator] {
        if !hosts.iter().any(|h| h.role == role) {
            return Err(HostsError::Missing(role));
        }
    }
    hosts.sort_by_key(|h| h.role);
    Ok(hosts)
}

/// `HOST[:PORT]` or `[IPV6][:PORT]` (a bare IPv6 address takes no port).
fn split_host_port(addr: &str) -> Result<(String, Option<u16>), String> {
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
    if host.is_empty() || host.chars().any(|c| c.is_whitespace() || matches!(c, '/' | '[' | ']' | '=' | ',' | '@')) {
        return Err(format!("`{host}` is not a host name or address"));
    }
    let port = match port {
        None => None,
        Some(p) => match p.parse::<u16>() {
            Ok(n) if n > 0 => Some(n),
            _ => return Err(format!("the port must be in 1..=65535, got `{p}`")),
        },
    };
    Ok((host.to_string(), port))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn h(role: Role, host: &str, port: u16) -> Host {
        Host { role, host: host.into(), port, router: None }
    }

    #[test]
    fn hosts_parse_with_default_ports_ipv6_and_refuse_bad_items() {
        let hosts = parse_hosts("slave=192.0.2.20, master=m.example:9000,emulator=[2001:db8::1]:7000", &[]).unwrap();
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
        let with_op = parse_hosts("master=a,slave=b,emulator=c,operator=::1", &[]).unwrap();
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
            ("master=a@desk,slave=b,emulator=c", "`master=a@desk`: no --router is named `desk`"),
        ] {
            let e = parse_hosts(bad, &[]).unwrap_err().to_string();
            assert!(e.contains(why), "{bad}: {e}");
        }
    }

    #[test]
    fn routers_parse_and_each_client_names_its_router() {
        let items = ["desk=192.0.2.1".to_string(), " lab = [2001:db8::2]:7000".to_string()];
        let routers = parse_routers(&items).unwrap();
        assert_eq!(routers[0], RouterHost { name: "desk".into(), host: "192.0.2.1".into(), port: 7447 });
        assert_eq!(routers[1].endpoint(Transport::Quic), "quic/[2001:db8::2]:7000");
        let hosts = parse_hosts("master=192.0.2.30@desk,slave=192.0.2.20@lab,emulator=[::1]@lab", &routers).unwrap();
        let at: Vec<(&str, Option<&str>)> = hosts.iter().map(|h| (h.host.as_str(), h.router.as_deref())).collect();
        assert_eq!(at, [("192.0.2.30", Some("desk")), ("192.0.2.20", Some("lab")), ("::1", Some("lab"))]);
        // One router: it goes unsaid; clients share a host freely (none listens).
        let one = parse_routers(&["edge=10.0.0.1:7000".to_string()]).unwrap();
        let hosts = parse_hosts("master=10.0.0.9,slave=10.0.0.9,emulator=10.0.0.9@edge", &one).unwrap();
        assert!(hosts.iter().all(|h| h.router.as_deref() == Some("edge")), "{hosts:?}");
        for (bad, why) in [
            ("master=a,slave=b@lab,emulator=c@lab", "`master=a`: name its router, ROLE=HOST@ROUTER"),
            ("master=a@hub,slave=b@lab,emulator=c@lab", "`master=a@hub`: no --router is named `hub`"),
            ("master=a:9000@desk,slave=b@lab,emulator=c@lab", "`master=a:9000@desk`: a client of a router listens"),
            ("master=@desk,slave=b@lab,emulator=c@lab", "is not a host"),
        ] {
            let e = parse_hosts(bad, &routers).unwrap_err().to_string();
            assert!(e.contains(why), "{bad}: {e}");
        }
        for (bad, why) in [
            (vec!["desk"], "expected NAME=HOST[:PORT], got `desk`"),
            (vec!["master=a"], "`master`: a router's name is letters"),
            (vec!["ca=a"], "`ca`: a router's name"),
            (vec!["slave-key=a"], "`slave-key`: a router's name"),
            (vec!["a.b=a"], "`a.b`: a router's name"),
            (vec!["=a"], "``: a router's name"),
            (vec!["r=a", "r=b"], "the router `r` is given twice"),
            (vec!["r=a", "s=a:7447"], "the routers `r` and `s` are both at a:7447"),
            (vec!["r=a:99999"], "the port must be in"),
        ] {
            let items: Vec<String> = bad.iter().map(|s| s.to_string()).collect();
            let e = parse_routers(&items).unwrap_err().to_string();
            assert!(e.contains(why), "{bad:?}: {e}");
        }
    }
}
