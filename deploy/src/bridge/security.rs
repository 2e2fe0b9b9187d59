//! How a bridge's zenoh session is opened and secured: the endpoint it is given, the TLS and
//! user/password settings checked before the session opens, and the zenoh configuration they
//! become.

use anyhow::{Context, Result, anyhow};

/// `E` as a zenoh endpoint: `tcp/HOST:PORT` or `tls/HOST:PORT` as given, a bare port on
/// 127.0.0.1 (`7447` → `tcp/127.0.0.1:7447`); anything else is refused.
pub fn endpoint(text: &str) -> Result<String, String> {
    if text.parse::<u16>().is_ok() {
        return Ok(format!("tcp/127.0.0.1:{text}"));
    }
    let ok = ["tcp/", "tls/"].iter().any(|scheme| {
        text.strip_prefix(scheme)
            .and_then(|rest| rest.rsplit_once(':'))
            .is_some_and(|(host, port)| !host.is_empty() && port.parse::<u16>().is_ok())
    });
    if ok {
        Ok(text.to_string())
    } else {
        Err(format!(
            "`{text}` is not an endpoint: give tcp/HOST:PORT, tls/HOST:PORT or a port (on \
             127.0.0.1)"
        ))
    }
}

/// How a session secures its link (all optional; see the README's "Actors on other hosts").
/// Paths are as given: the bridge reads them when it opens its session.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Security {
    /// TLS, actor host: the certificate authority that signed the learner host's certificate
    /// (PEM; without it, the system's roots).
    pub tls_root_ca: Option<String>,
    /// TLS, learner host: its certificate (PEM).
    pub tls_certificate: Option<String>,
    /// TLS, learner host: its private key (PEM).
    pub tls_private_key: Option<String>,
    /// User/password, actor host: its user name.
    pub user: Option<String>,
    /// User/password, actor host: a file holding its password.
    pub password_file: Option<String>,
    /// User/password, learner host: a file of `user:password` lines it accepts.
    pub users_file: Option<String>,
}

impl Security {
    /// The bridge's flags for the settings given, in the order of the fields.
    pub fn flags(&self) -> Vec<String> {
        [
            ("--tls-root-ca", &self.tls_root_ca),
            ("--tls-certificate", &self.tls_certificate),
            ("--tls-private-key", &self.tls_private_key),
            ("--user", &self.user),
            ("--password-file", &self.password_file),
            ("--users-file", &self.users_file),
        ]
        .into_iter()
        .filter_map(|(flag, v)| v.as_ref().map(|v| [flag.to_string(), v.clone()]))
        .flatten()
        .collect()
    }

    /// One line naming what does not fit: a file that cannot be read, a certificate without
    /// its key or a user without a password, or TLS settings beside a `tcp/` `endpoint`
    /// (`listens`: the learner host's) or a `tls/` one without them.
    pub fn check(&self, endpoint: &str, listens: bool) -> Result<(), String> {
        let files = [
            ("--tls-root-ca", &self.tls_root_ca),
            ("--tls-certificate", &self.tls_certificate),
            ("--tls-private-key", &self.tls_private_key),
            ("--password-file", &self.password_file),
            ("--users-file", &self.users_file),
        ];
        for (flag, file) in files {
            if let Some(file) = file {
                std::fs::File::open(file).map_err(|e| format!("{flag} {file}: {e}"))?;
            }
        }
        if self.tls_certificate.is_some() != self.tls_private_key.is_some() {
            return Err("--tls-certificate and --tls-private-key go together".to_string());
        }
        if self.user.is_some() != self.password_file.is_some() {
            return Err("--user and --password-file go together".to_string());
        }
        let tls = endpoint.starts_with("tls/");
        let settings = if listens {
            self.tls_certificate.is_some()
        } else {
            self.tls_root_ca.is_some()
        };
        match (tls, settings, listens) {
            (true, false, true) => Err(format!(
                "--listen {endpoint} needs --tls-certificate and --tls-private-key"
            )),
            (false, true, true) => Err(format!(
                "--tls-certificate is for a tls/ endpoint, not --listen {endpoint}"
            )),
            (false, true, false) => Err(format!(
                "--tls-root-ca is for a tls/ endpoint, not --connect {endpoint}"
            )),
            _ => Ok(()),
        }
    }
}

/// The zenoh configuration of one side: peer mode, no scouting, listening on `listen` (only)
/// and connecting to `connect` (only).
pub(super) fn config(
    listen: Option<&str>,
    connect: Option<&str>,
    security: &Security,
) -> Result<zenoh::Config> {
    let mut c = zenoh::Config::default();
    let mut set = |key: &str, value: String| {
        c.insert_json5(key, &value)
            .map_err(|e| anyhow!("zenoh setting {key} = {value}: {e}"))
    };
    let list = |e: Option<&str>| serde_json::to_string(&e.into_iter().collect::<Vec<_>>());
    set("mode", "\"peer\"".into())?;
    set("scouting/multicast/enabled", "false".into())?;
    set("scouting/gossip/enabled", "false".into())?;
    set("listen/endpoints", list(listen)?)?;
    set("connect/endpoints", list(connect)?)?;
    let quoted = |v: &str| serde_json::to_string(v).expect("a string");
    let password = match &security.password_file {
        Some(file) => Some(
            std::fs::read_to_string(file)
                .with_context(|| format!("cannot read the password file {file}"))?
                .trim()
                .to_string(),
        ),
        None => None,
    };
    for (key, value) in [
        (
            "transport/link/tls/root_ca_certificate",
            &security.tls_root_ca,
        ),
        (
            "transport/link/tls/listen_certificate",
            &security.tls_certificate,
        ),
        (
            "transport/link/tls/listen_private_key",
            &security.tls_private_key,
        ),
        ("transport/auth/usrpwd/user", &security.user),
        ("transport/auth/usrpwd/password", &password),
        (
            "transport/auth/usrpwd/dictionary_file",
            &security.users_file,
        ),
    ] {
        if let Some(v) = value {
            set(key, quoted(v))?;
        }
    }
    Ok(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_are_checked_and_a_bare_port_is_local() {
        assert_eq!(endpoint("7447").unwrap(), "tcp/127.0.0.1:7447");
        assert_eq!(endpoint("tcp/10.0.0.2:9000").unwrap(), "tcp/10.0.0.2:9000");
        assert_eq!(endpoint("tls/learner:9000").unwrap(), "tls/learner:9000");
        for bad in ["udp/1.2.3.4:5", "tcp/:5", "tcp/host", "host:5", "70000"] {
            let e = endpoint(bad).unwrap_err();
            assert!(e.contains(&format!("`{bad}`")), "{e}");
        }
    }

    /// The security settings become the bridge's flags and the zenoh keys, and each misfit is
    /// one line: TLS settings beside a tcp/ endpoint, a tls/ listener without its certificate,
    /// half a pair, a file that is not there.
    #[test]
    fn security_settings_are_checked_and_reach_zenoh() {
        let dir = std::env::temp_dir().join(format!("lsa-security-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = |name: &str, text: &str| {
            let path = dir.join(name);
            std::fs::write(&path, text).unwrap();
            path.to_str().unwrap().to_string()
        };
        let (cert, key, users) = (file("c.pem", "c"), file("k.pem", "k"), file("u", "a:b\n"));
        let learner = Security {
            tls_certificate: Some(cert.clone()),
            tls_private_key: Some(key.clone()),
            users_file: Some(users.clone()),
            ..Security::default()
        };
        assert_eq!(learner.check("tls/0.0.0.0:7447", true), Ok(()));
        assert_eq!(
            learner.flags(),
            [
                "--tls-certificate",
                &cert,
                "--tls-private-key",
                &key,
                "--users-file",
                &users
            ]
        );
        let e = learner.check("tcp/0.0.0.0:7447", true).unwrap_err();
        assert!(e.contains("not --listen tcp/0.0.0.0:7447"), "{e}");
        let e = Security::default()
            .check("tls/0.0.0.0:7447", true)
            .unwrap_err();
        assert!(
            e.contains("needs --tls-certificate and --tls-private-key"),
            "{e}"
        );
        let half = Security {
            tls_private_key: None,
            ..learner.clone()
        };
        assert!(
            half.check("tls/h:1", true)
                .unwrap_err()
                .contains("go together")
        );
        let gone = Security {
            users_file: Some(dir.join("none").to_str().unwrap().to_string()),
            ..learner.clone()
        };
        let e = gone.check("tls/h:1", true).unwrap_err();
        assert!(e.starts_with("--users-file ") && e.contains("none"), "{e}");

        let password = file("p", "  s3cret\n");
        let actor = Security {
            tls_root_ca: Some(cert.clone()),
            user: Some("host-b".into()),
            password_file: Some(password.clone()),
            ..Security::default()
        };
        assert_eq!(actor.check("tls/h:1", false), Ok(()));
        let e = actor.check("tcp/h:1", false).unwrap_err();
        assert!(e.contains("--tls-root-ca is for a tls/ endpoint"), "{e}");
        // Without a root CA the system's roots are used: a tls/ endpoint is fine.
        assert_eq!(Security::default().check("tls/h:1", false), Ok(()));
        let c = config(None, Some("tls/h:1"), &actor).unwrap();
        let get = |key: &str| c.get_json(key).unwrap();
        assert_eq!(get("transport/auth/usrpwd/user"), "\"host-b\"");
        // The password file's surrounding whitespace is not part of the password.
        assert_eq!(get("transport/auth/usrpwd/password"), "\"s3cret\"");
        assert_eq!(
            get("transport/link/tls/root_ca_certificate"),
            serde_json::to_string(&cert).unwrap()
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
