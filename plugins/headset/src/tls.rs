//! HTTPS and WSS for the headset link (plain Rust, no Bevy types). WebXR needs a secure
//! context: `http://` works on loopback only, so a headset on the lab's network needs the page
//! over HTTPS. A lab with its own certificate gives it (`--tls-cert`, `--tls-key`, PEM);
//! otherwise holospray makes a self-signed one once and keeps it, so the headset's browser is
//! asked to accept it only the first time. Its SHA-256 fingerprint is printed, to compare with
//! what the browser shows.

use rustls_pki_types::pem::PemObject;
use rustls_pki_types::{CertificateDer, PrivateKeyDer};
use std::net::{IpAddr, SocketAddr};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A server identity: the rustls configuration and what to tell the user about it.
#[derive(Clone)]
pub struct TlsIdentity {
    pub config: Arc<rustls::ServerConfig>,
    /// SHA-256 of the certificate (DER), hex pairs separated by colons, as browsers show it.
    pub fingerprint: String,
    /// Where the certificate came from (for the log).
    pub source: String,
}

impl std::fmt::Debug for TlsIdentity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TlsIdentity")
            .field("fingerprint", &self.fingerprint)
            .field("source", &self.source)
            .finish()
    }
}

/// SHA-256 of `der` as `AB:CD:…`.
pub fn fingerprint(der: &[u8]) -> String {
    let d = ring::digest::digest(&ring::digest::SHA256, der);
    d.as_ref().iter().map(|b| format!("{b:02X}")).collect::<Vec<_>>().join(":")
}

fn identity(
    certs: Vec<CertificateDer<'static>>,
    key: PrivateKeyDer<'static>,
    source: String,
) -> Result<TlsIdentity, String> {
    let fingerprint = fingerprint(certs.first().ok_or("no certificate")?.as_ref());
    // ring, not aws-lc-rs (which needs cmake to build). Deprecated in rustls 0.23.48 for
    // having no post-quantum key exchange: what a lab link between a PC and a headset can do
    // without, for now.
    #[allow(deprecated)]
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    let config = rustls::ServerConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .map_err(|e| e.to_string())?
        .with_no_client_auth()
        .with_single_cert(certs, key)
        .map_err(|e| format!("{source}: the key does not go with the certificate: {e}"))?;
    Ok(TlsIdentity { config: Arc::new(config), fingerprint, source })
}

/// The lab's own certificate (chain) and private key, PEM files.
pub fn load(cert: &Path, key: &Path) -> Result<TlsIdentity, String> {
    let certs: Vec<CertificateDer<'static>> = CertificateDer::pem_file_iter(cert)
        .map_err(|e| format!("cannot read the certificate {}: {e}", cert.display()))?
        .collect::<Result<_, _>>()
        .map_err(|e| format!("{}: not a PEM certificate: {e}", cert.display()))?;
    if certs.is_empty() {
        return Err(format!(
            "{}: no certificate in it (a PEM file with a BEGIN CERTIFICATE block)",
            cert.display()
        ));
    }
    let key = PrivateKeyDer::from_pem_file(key).map_err(|e| {
        format!(
            "cannot read a private key from {} (PEM, PKCS#8, PKCS#1 or SEC1): {e}",
            key.display()
        )
    })?;
    identity(certs, key, format!("{}", cert.display()))
}

/// Where the self-signed certificate is kept: `$XDG_CONFIG_HOME/holospray/tls`, else
/// `~/.config/holospray/tls`.
pub fn default_dir() -> Option<PathBuf> {
    let base = std::env::var_os("XDG_CONFIG_HOME")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".config")))?;
    Some(base.join("holospray").join("tls"))
}

/// The names a headset may reach this machine by: localhost and loopback, the listen address
/// (or, listening on all interfaces, the address of the interface that has the default
/// route), and the host name.
pub fn local_names(listen: SocketAddr) -> Vec<String> {
    let mut names = vec!["localhost".to_string(), "127.0.0.1".into(), "::1".into()];
    let ip = if listen.ip().is_unspecified() { primary_ip() } else { Some(listen.ip()) };
    if let Some(ip) = ip {
        names.push(ip.to_string());
    }
    if let Ok(h) = std::fs::read_to_string("/etc/hostname") {
        let h = h.trim();
        if !h.is_empty() && h.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '.') {
            names.push(h.to_string());
            if !h.contains('.') {
                names.push(format!("{h}.local"));
            }
        }
    }
    let mut seen = std::collections::HashSet::new();
    names.retain(|n| seen.insert(n.clone()));
    names
}

/// The address of the interface with the default route (no packet is sent: connecting a UDP
/// socket only picks the route).
pub fn primary_ip() -> Option<IpAddr> {
    let s = std::net::UdpSocket::bind("0.0.0.0:0").ok()?;
    s.connect("192.0.2.1:9").ok()?; // TEST-NET-1: never routed anywhere real
    let ip = s.local_addr().ok()?.ip();
    (!ip.is_unspecified()).then_some(ip)
}

/// The self-signed identity kept in `dir` (made there, for `names`, if it is missing or was
/// made for other names). Returns it and whether it was made now.
pub fn self_signed(dir: &Path, names: &[String]) -> Result<(TlsIdentity, bool), String> {
    let (cert_path, key_path, names_path) =
        (dir.join("cert.pem"), dir.join("key.pem"), dir.join("names.txt"));
    let wanted = names.join("\n");
    let kept = std::fs::read_to_string(&names_path).ok();
    if kept.as_deref() == Some(wanted.as_str())
        && cert_path.exists()
        && key_path.exists()
        && let Ok(id) = load(&cert_path, &key_path)
    {
        let source = format!("{} (kept)", cert_path.display());
        return Ok((TlsIdentity { source, ..id }, false));
    }
    let made = rcgen::generate_simple_self_signed(names.to_vec())
        .map_err(|e| format!("cannot make a certificate for {names:?}: {e}"))?;
    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let write = |path: &Path, text: &str, private: bool| -> Result<(), String> {
        use std::io::Write as _;
        let mut o = std::fs::OpenOptions::new();
        o.write(true).create(true).truncate(true);
        #[cfg(unix)]
        if private {
            std::os::unix::fs::OpenOptionsExt::mode(&mut o, 0o600);
        }
        let _ = private;
        let mut f = o.open(path).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        f.write_all(text.as_bytes()).map_err(|e| format!("cannot write {}: {e}", path.display()))
    };
    write(&key_path, &made.signing_key.serialize_pem(), true)?;
    write(&cert_path, &made.cert.pem(), false)?;
    write(&names_path, &wanted, false)?;
    let key = PrivateKeyDer::try_from(made.signing_key.serialize_der())
        .map_err(|e| format!("the new key: {e}"))?;
    let id =
        identity(vec![made.cert.der().clone()], key, format!("{} (new)", cert_path.display()))?;
    Ok((id, true))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_self_signed_identity_is_made_once_kept_and_remade_for_other_names() {
        let dir = std::env::temp_dir().join(format!("holospray-tls-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let names = vec!["localhost".to_string(), "127.0.0.1".into()];
        let (a, new_a) = self_signed(&dir, &names).unwrap();
        let (b, new_b) = self_signed(&dir, &names).unwrap();
        assert!(new_a && !new_b);
        assert_eq!(a.fingerprint, b.fingerprint, "kept");
        assert_eq!(a.fingerprint.len(), 32 * 3 - 1);
        let (c, new_c) = self_signed(&dir, &["localhost".to_string()]).unwrap();
        assert!(new_c && c.fingerprint != a.fingerprint, "other names: a new certificate");
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt as _;
            let mode = std::fs::metadata(dir.join("key.pem")).unwrap().permissions().mode();
            assert_eq!(mode & 0o077, 0, "the key is private");
        }
        // A damaged key or certificate is refused with the file's name.
        std::fs::write(dir.join("bad.pem"), "not pem").unwrap();
        let e = load(&dir.join("bad.pem"), &dir.join("key.pem")).unwrap_err();
        assert!(e.contains("bad.pem") && e.contains("no certificate"), "{e}");
        let e = load(&dir.join("cert.pem"), &dir.join("bad.pem")).unwrap_err();
        assert!(e.contains("private key") && e.contains("bad.pem"), "{e}");
        let e = load(&dir.join("cert.pem"), &dir.join("missing.pem")).unwrap_err();
        assert!(e.contains("missing.pem"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_names_include_loopback_and_the_listen_address() {
        let n = local_names("10.1.2.3:8090".parse().unwrap());
        assert!(n.contains(&"localhost".to_string()) && n.contains(&"10.1.2.3".to_string()));
        let set: std::collections::HashSet<_> = n.iter().collect();
        assert_eq!(set.len(), n.len(), "no repeats");
    }
}
