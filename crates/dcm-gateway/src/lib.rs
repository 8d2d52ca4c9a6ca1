//! The stack beyond one machine, over Zenoh: what `dcm-gateway serve` publishes and takes
//! (the key expressions and their JSON messages, [`wire`]), the operator's authenticated task
//! requests ([`operator`]), and the Zenoh session both sides open ([`session`]). The remote
//! `dcm-monitor --zenoh` uses the same types to rebuild the recording's topics on another host.

#![warn(missing_docs)]

pub mod operator;
pub mod wire;

/// Errors of the gateway library.
#[derive(Debug, thiserror::Error)]
pub enum GatewayError {
    /// The ipc prefix cannot be a Zenoh key expression's part.
    #[error("ipc prefix {0:?} cannot be a Zenoh key expression")]
    Prefix(String),
    /// Zenoh refused (configuration, session).
    #[error("zenoh: {0}")]
    Zenoh(String),
}

/// `dcm/<prefix>/<leaf>` (a prefix with Zenoh's wildcard or reserved characters is refused).
pub fn key(prefix: &str, leaf: &str) -> Result<String, GatewayError> {
    let p = prefix.trim_matches('/');
    if p.is_empty() || p.contains(['*', '$', '?', '#']) {
        return Err(GatewayError::Prefix(prefix.into()));
    }
    Ok(format!("dcm/{p}/{leaf}"))
}

/// A Zenoh peer session listening on `listen` and connecting to `connect` (TCP endpoints
/// such as `tcp/127.0.0.1:7447`), multicast scouting off: it reaches only what it is told to.
pub fn session(listen: &[String], connect: &[String]) -> Result<zenoh::Session, GatewayError> {
    use zenoh::Wait;
    let mut c = zenoh::Config::default();
    let json =
        |v: &[String]| serde_json::to_string(v).map_err(|e| GatewayError::Zenoh(e.to_string()));
    let entries = [
        ("mode", "\"peer\"".to_string()),
        ("scouting/multicast/enabled", "false".to_string()),
        ("listen/endpoints", json(listen)?),
        ("connect/endpoints", json(connect)?),
    ];
    for (k, v) in entries {
        c.insert_json5(k, &v)
            .map_err(|e| GatewayError::Zenoh(format!("config {k}: {e}")))?;
    }
    zenoh::open(c)
        .wait()
        .map_err(|e| GatewayError::Zenoh(format!("opening the session: {e}")))
}
