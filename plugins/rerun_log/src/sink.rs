//! Where the log goes: `--rerun save FILE.rrd | spawn | connect [URL]`.

use std::path::{Path, PathBuf};

/// The default address of a Rerun viewer's gRPC server.
pub const DEFAULT_URL: &str = "rerun+http://127.0.0.1:9876/proxy";

/// Where a trial's Rerun log goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RerunSink {
    /// An .rrd file (open it with `rerun FILE.rrd`).
    Save(PathBuf),
    /// A Rerun viewer started from `rerun` on the PATH (or one already listening on 9876).
    Spawn,
    /// A running viewer or server at this gRPC URL.
    Connect(String),
}

impl RerunSink {
    /// Parses the words after `--rerun`.
    pub fn parse(words: &[String]) -> Result<Self, String> {
        let usage = "--rerun takes `save FILE.rrd`, `spawn` or `connect [URL]` (URL like \
                     rerun+http://127.0.0.1:9876/proxy)";
        match words {
            [how, path] if how == "save" => {
                if path.is_empty() {
                    return Err(format!("--rerun save needs a file name; {usage}"));
                }
                Ok(RerunSink::Save(PathBuf::from(path)))
            }
            [how] if how == "save" => Err(format!("--rerun save needs a file name; {usage}")),
            [how] if how == "spawn" => Ok(RerunSink::Spawn),
            [how] if how == "connect" => Ok(RerunSink::Connect(DEFAULT_URL.into())),
            [how, url] if how == "connect" => {
                check_url(url)?;
                Ok(RerunSink::Connect(url.clone()))
            }
            _ => Err(format!("cannot read `--rerun {}`: {usage}", words.join(" "))),
        }
    }

    /// The sink of one trial among several (a study): a saved file gets the trial's name
    /// before its extension (`study.rrd` → `study-p01-t1-manual-area.rrd`); a viewer gets
    /// every trial as its own recording.
    pub fn for_trial(&self, trial: &str) -> Self {
        match self {
            RerunSink::Save(path) => RerunSink::Save(with_suffix(path, trial)),
            other => other.clone(),
        }
    }
}

fn with_suffix(path: &Path, trial: &str) -> PathBuf {
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let ext = path.extension().map(|e| e.to_string_lossy().into_owned());
    let name = match ext {
        Some(ext) => format!("{stem}-{trial}.{ext}"),
        None => format!("{stem}-{trial}.rrd"),
    };
    path.with_file_name(name)
}

/// The host and port of a `rerun+http://HOST:PORT/proxy` address (port 9876 when absent).
pub fn socket_addr(url: &str) -> Result<std::net::SocketAddr, String> {
    use std::net::ToSocketAddrs;
    check_url(url)?;
    let rest = url.split_once("://").map(|(_, r)| r).unwrap_or(url);
    let host_port = rest.split('/').next().unwrap_or_default();
    holospray::net::with_default_port(host_port, 9876)
        .to_socket_addrs()
        .ok()
        .and_then(|mut a| a.next())
        .ok_or_else(|| format!("cannot resolve the host of {url}"))
}

fn check_url(url: &str) -> Result<(), String> {
    let scheme_ok =
        ["rerun://", "rerun+http://", "rerun+https://"].iter().any(|s| url.starts_with(s));
    if !scheme_ok || !url.trim_end_matches('/').ends_with("/proxy") {
        return Err(format!(
            "`{url}` is not a Rerun gRPC address: it must start with rerun://, rerun+http:// or \
             rerun+https:// and end with /proxy, e.g. {DEFAULT_URL}"
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn words(s: &str) -> Vec<String> {
        s.split_whitespace().map(String::from).collect()
    }

    #[test]
    fn parses_the_three_sinks() {
        assert_eq!(RerunSink::parse(&words("save a/b.rrd")), Ok(RerunSink::Save("a/b.rrd".into())));
        assert_eq!(RerunSink::parse(&words("spawn")), Ok(RerunSink::Spawn));
        assert_eq!(RerunSink::parse(&words("connect")), Ok(RerunSink::Connect(DEFAULT_URL.into())));
        assert_eq!(
            RerunSink::parse(&words("connect rerun+http://10.0.0.2:9877/proxy")),
            Ok(RerunSink::Connect("rerun+http://10.0.0.2:9877/proxy".into()))
        );
    }

    #[test]
    fn refuses_what_it_cannot_read_and_says_what_it_takes() {
        for bad in [
            "",
            "save",
            "open x.rrd",
            "spawn now",
            "connect http://x:9876/proxy",
            "connect rerun+http://x:9876",
        ] {
            let e = RerunSink::parse(&words(bad)).unwrap_err();
            assert!(e.contains("rerun"), "{bad}: {e}");
        }
        let e = RerunSink::parse(&words("connect http://x:9876")).unwrap_err();
        assert!(e.contains("/proxy") && e.contains("rerun+http://"), "{e}");
    }

    #[test]
    fn finds_the_socket_of_a_url() {
        assert_eq!(socket_addr(DEFAULT_URL).unwrap().to_string(), "127.0.0.1:9876");
        assert_eq!(
            socket_addr("rerun+http://127.0.0.1:9877/proxy").unwrap().to_string(),
            "127.0.0.1:9877"
        );
        assert_eq!(socket_addr("rerun://127.0.0.1/proxy").unwrap().port(), 9876);
        assert!(socket_addr("http://127.0.0.1:9877/proxy").is_err());
    }

    #[test]
    fn a_study_saves_one_file_per_trial_beside_the_given_one() {
        let s = RerunSink::Save("out/study.rrd".into());
        assert_eq!(
            s.for_trial("p01-t1-manual-area"),
            RerunSink::Save("out/study-p01-t1-manual-area.rrd".into())
        );
        assert_eq!(RerunSink::Save("x".into()).for_trial("t"), RerunSink::Save("x-t.rrd".into()));
        assert_eq!(RerunSink::Spawn.for_trial("t"), RerunSink::Spawn);
    }
}
