//! The Zenoh configurations of the two sides: TCP only, no scouting (nothing is announced or
//! listened for beyond the one endpoint given), user/password authentication.
use crate::creds::Credentials;
use crate::BridgeError;
use std::path::Path;
use zenoh::Config;

fn set(c: &mut Config, key: &str, json5: &str) -> Result<(), BridgeError> {
    c.insert_json5(key, json5)
        .map_err(|e| BridgeError::zenoh(format!("config {key}"), e))
}

fn quoted(s: &str) -> String {
    serde_json::Value::String(s.to_string()).to_string()
}

/// Refuses anything but `tcp/ADDR:PORT` (`ringswarm_rt::endpoint`): the only transport this
/// build links, with an address some host can have.
pub fn check_endpoint(e: &str) -> Result<(), BridgeError> {
    ringswarm_rt::endpoint::check_endpoint(e)
        .map_err(|err| BridgeError::Protocol(format!("endpoint {err}")))
}

fn common(c: &mut Config) -> Result<(), BridgeError> {
    set(c, "scouting/multicast/enabled", "false")?;
    set(c, "scouting/gossip/enabled", "false")?;
    // no admin space: nobody can query the bridge's internals
    set(c, "adminspace/enabled", "false")?;
    Ok(())
}

/// The hub: a router listening on `listen` only, accepting the users of `dictionary`.
pub fn hub(listen: &str, creds: &Credentials, dictionary: &Path) -> Result<Config, BridgeError> {
    check_endpoint(listen)?;
    let mut c = Config::default();
    set(&mut c, "mode", "\"router\"")?;
    set(&mut c, "listen/endpoints", &format!("[{}]", quoted(listen)))?;
    set(&mut c, "connect/endpoints", "[]")?;
    common(&mut c)?;
    set(
        &mut c,
        "transport/auth/usrpwd",
        &format!(
            "{{user: {}, password: {}, dictionary_file: {}}}",
            quoted(&creds.user),
            quoted(&creds.password),
            quoted(&dictionary.display().to_string())
        ),
    )?;
    Ok(c)
}

/// A remote bridge: a client of `connect`, listening nowhere; `creds` may be absent (then the
/// hub refuses it: the test of a client without credentials).
pub fn remote(connect: &str, creds: Option<&Credentials>) -> Result<Config, BridgeError> {
    check_endpoint(connect)?;
    let mut c = Config::default();
    set(&mut c, "mode", "\"client\"")?;
    set(
        &mut c,
        "connect/endpoints",
        &format!("[{}]", quoted(connect)),
    )?;
    set(&mut c, "listen/endpoints", "[]")?;
    common(&mut c)?;
    if let Some(creds) = creds {
        set(
            &mut c,
            "transport/auth/usrpwd",
            &format!(
                "{{user: {}, password: {}}}",
                quoted(&creds.user),
                quoted(&creds.password)
            ),
        )?;
    }
    Ok(c)
}

/// A publisher of the run's frames on `key` (`what` names it in errors): blocking congestion
/// control (a frame is never dropped) and express (sent at once, not batched). One place, so
/// the hub, the remote bridge and the one-hop probe send alike.
pub fn frames_publisher(
    session: &zenoh::Session,
    key: String,
    what: &str,
) -> Result<zenoh::pubsub::Publisher<'static>, BridgeError> {
    use zenoh::Wait;
    session
        .declare_publisher(key)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .express(true)
        .wait()
        .map_err(|e| BridgeError::zenoh(format!("declaring the {what} publisher"), e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_are_tcp_with_a_port() {
        assert!(check_endpoint("tcp/10.77.0.1:7447").is_ok());
        assert!(check_endpoint("tcp/[::1]:7447").is_ok());
        for bad in [
            "udp/1.2.3.4:1",
            "tcp/1.2.3.4",
            "tcp/:1",
            "tcp/h:99999",
            "tcp/999.1.1.1:7447",
        ] {
            assert!(check_endpoint(bad).is_err(), "{bad}");
        }
        let creds = Credentials {
            user: "u".into(),
            password: "p\"q".into(),
        };
        assert!(hub("tcp/127.0.0.1:7447", &creds, Path::new("/tmp/d")).is_ok());
        assert!(remote("tcp/127.0.0.1:7447", Some(&creds)).is_ok());
    }
}
