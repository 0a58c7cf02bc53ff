//! How a worker joins the cluster: the servers, its name, its credentials and TLS files.

/// How a worker joins the cluster.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ClusterConfig {
    /// The NATS servers (`nats://host:port`, `tls://…`), any of the cluster's.
    pub urls: Vec<String>,
    /// The worker's name, in the leases it holds. A worker restarted with the same name
    /// takes its leases back at once; two workers running with one name would share them.
    pub worker: String,
    /// How it proves who it is to the servers, and how it checks theirs.
    pub auth: NatsAuth,
}

/// A worker's NATS credentials and TLS files (`flexid serve --nats-token`, …). Its
/// `Debug` names which are set, never a secret.
#[derive(Clone, Default, PartialEq, Eq)]
pub struct NatsAuth {
    /// A token (`authorization { token: … }` on the servers).
    pub token: Option<String>,
    /// A user and password.
    pub user_password: Option<(String, String)>,
    /// A PEM file of the certificate authorities the servers' certificates are checked
    /// against (TLS then required; a `tls://` URL without it checks against the system's
    /// roots).
    pub ca_file: Option<std::path::PathBuf>,
    /// A PEM certificate and key of this worker, for servers that verify their clients.
    pub client_cert: Option<(std::path::PathBuf, std::path::PathBuf)>,
}

impl std::fmt::Debug for NatsAuth {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NatsAuth")
            .field("token", &self.token.as_ref().map(|_| "…"))
            .field("user", &self.user_password.as_ref().map(|(u, _)| u))
            .field("ca_file", &self.ca_file)
            .field("client_cert", &self.client_cert.as_ref().map(|(c, _)| c))
            .finish()
    }
}

impl NatsAuth {
    /// The options of a connection with these credentials.
    pub(super) fn options(&self) -> async_nats::ConnectOptions {
        let mut o = async_nats::ConnectOptions::new();
        if let Some(t) = &self.token {
            o = o.token(t.clone());
        }
        if let Some((u, p)) = &self.user_password {
            o = o.user_and_password(u.clone(), p.clone());
        }
        if let Some(ca) = &self.ca_file {
            o = o.add_root_certificates(ca.clone()).require_tls(true);
        }
        if let Some((cert, key)) = &self.client_cert {
            o = o
                .add_client_certificate(cert.clone(), key.clone())
                .require_tls(true);
        }
        o
    }
}

impl ClusterConfig {
    /// `--nats a,b,c` and `--worker NAME`, checked.
    pub fn new(urls: &str, worker: &str) -> Result<Self, String> {
        let urls: Vec<String> = urls
            .split(',')
            .map(str::trim)
            .filter(|u| !u.is_empty())
            .map(String::from)
            .collect();
        if urls.is_empty() {
            return Err("--nats: give at least one URL, e.g. nats://127.0.0.1:4222".into());
        }
        if !(1..=32).contains(&worker.len())
            || !worker
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            return Err(format!(
                "--worker '{worker}': 1 to 32 characters from A-Z a-z 0-9 - _"
            ));
        }
        Ok(Self {
            urls,
            worker: worker.to_string(),
            auth: NatsAuth::default(),
        })
    }
}

/// The URLs without the user and password some carry (`nats://user:pass@host`).
pub(super) fn redacted(urls: &[String]) -> Vec<String> {
    urls.iter()
        .map(|u| match (u.find("://"), u.rfind('@')) {
            (Some(i), Some(j)) if j > i => format!("{}://…@{}", &u[..i], &u[j + 1..]),
            _ => u.clone(),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_config_needs_a_url_and_a_plain_worker_name() {
        let c = ClusterConfig::new("nats://a:1, nats://b:2,", "w-1").unwrap();
        assert_eq!(c.urls, ["nats://a:1", "nats://b:2"]);
        assert_eq!(c.worker, "w-1");
        assert!(ClusterConfig::new(" , ", "w").is_err());
        assert!(ClusterConfig::new("nats://a:1", "a.b").is_err());
        assert!(ClusterConfig::new("nats://a:1", "").is_err());
    }

    #[test]
    fn a_url_s_user_and_password_are_not_repeated() {
        let urls = [
            "nats://alice:s3cret@10.0.0.1:4222".to_string(),
            "tls://10.0.0.2:4222".to_string(),
        ];
        assert_eq!(
            redacted(&urls),
            ["nats://…@10.0.0.1:4222", "tls://10.0.0.2:4222"]
        );
    }
}
