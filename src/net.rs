//! Network addresses as people write them (plain Rust): the lab's links and the Rerun viewer
//! take `host`, `host:port`, an IP address, or an IPv6 address bare or in brackets.

/// `host_port` with `port` added when it gives none: `host`, `10.0.0.5`, `[::1]` and a bare
/// IPv6 address (`::1`, which gets brackets) take `port`; `host:9`, `[::1]:9` keep theirs.
/// The result goes to `ToSocketAddrs`, which says what is wrong with a bad one.
pub fn with_default_port(host_port: &str, port: u16) -> String {
    if let Some(rest) = host_port.strip_prefix('[') {
        return match rest.split_once(']') {
            Some((_, "")) => format!("{host_port}:{port}"),
            _ => host_port.to_string(),
        };
    }
    match host_port.matches(':').count() {
        0 => format!("{host_port}:{port}"),
        1 => host_port.to_string(),
        _ => format!("[{host_port}]:{port}"),
    }
}

#[cfg(test)]
mod tests {
    use super::with_default_port as w;
    use std::net::ToSocketAddrs;

    #[test]
    fn a_port_is_added_only_where_none_is_given() {
        assert_eq!(w("mocap", 3883), "mocap:3883");
        assert_eq!(w("10.0.0.5", 3883), "10.0.0.5:3883");
        assert_eq!(w("10.0.0.5:4000", 3883), "10.0.0.5:4000");
        assert_eq!(w("localhost:9", 3883), "localhost:9");
        assert_eq!(w("::1", 9876), "[::1]:9876");
        assert_eq!(w("[::1]", 9876), "[::1]:9876");
        assert_eq!(w("[::1]:9000", 9876), "[::1]:9000");
        for ok in ["127.0.0.1", "::1", "[::1]", "[::1]:9000"] {
            assert!(w(ok, 3883).to_socket_addrs().is_ok(), "{ok}");
        }
        // A bad port is left for the resolver to refuse.
        assert!(w("127.0.0.1:port", 3883).to_socket_addrs().is_err());
    }
}
