//! A rogue Zenoh client, for the security tests (`ringswarm-dev rogue`, never part of the
//! shipped binaries). It does what a foreign session on the run's network would try: connect
//! (on `quic/` with no certificate, one of another CA, an expired one, or a copy of the run's
//! bundle), sniff `ringswarm/**` to learn the run and its current tick, ask to join, and then,
//! for a while, publish on the run's keys:
//!
//! - on `up`: forged [`Up::States`] for the remote agents at the current tick, sniffed `up`
//!   frames replayed, garbage;
//! - on `down`: forged next and stop [`Down::Tick`]s, sniffed `down` frames replayed, garbage;
//! - on `alive`: a liveliness token of its own, declared and withdrawn over and over, so the
//!   hub sees withdrawals on the key the real bridge's token lives on ([`ringswarm_bridge::watch`]).
//!
//! It prints one JSON line saying what it managed ([`RogueReport`]). On `quic/` none of it may
//! even start: the hub takes only a certificate its run's CA signed, valid now, and one session
//! at a time.
use ringswarm_bridge::creds::TlsMaterial;
use ringswarm_bridge::wire::{self, Down, Hello, Up, BRIDGE_PROTO};
use ringswarm_bridge::{zconf, BridgeError};
use ringswarm_proto::msg::{AgentState, Tick};
use std::path::PathBuf;
use std::time::{Duration, Instant};
use zenoh::sample::Locality;
use zenoh::Wait;

/// What `ringswarm-dev rogue` is told.
#[derive(Debug, Clone)]
pub struct RogueOptions {
    pub connect: String,
    /// A bundle (CA, certificate, key), read as it is: validity is the hub's to judge.
    pub credentials: Option<PathBuf>,
    /// Or the CA to check the hub against, with an optional certificate and key.
    pub tls_ca: Option<PathBuf>,
    pub tls_cert: Option<PathBuf>,
    pub tls_key: Option<PathBuf>,
    /// How long to keep publishing once the run is found.
    pub duration: Duration,
    /// The agent ids to forge states for.
    pub ids: Vec<u32>,
}

/// What the rogue managed, printed as one JSON line.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct RogueReport {
    /// Whether Zenoh let it open a session at all.
    pub session: bool,
    /// Why not, if not.
    pub error: Option<String>,
    /// The run it found by sniffing.
    pub run: Option<String>,
    /// What its join request got: "welcome", "refused" or "none".
    pub join: String,
    /// Frames it sniffed on the run's keys.
    pub sniffed: u64,
    /// Messages it published on the run's keys.
    pub sent: u64,
    /// Liveliness tokens it declared on the run's `alive` key and withdrew.
    pub tokens_dropped: u64,
}

/// What sniffing taught it: the newest frames on `up` and `down`, the current tick.
#[derive(Default)]
struct Sniffed {
    last_up: Option<Vec<u8>>,
    last_down: Option<Vec<u8>>,
    tick: Tick,
}

impl Sniffed {
    fn note(&mut self, s: &zenoh::sample::Sample, rep: &mut RogueReport) {
        let key = s.key_expr().as_str();
        let bytes = s.payload().to_bytes().into_owned();
        rep.sniffed += 1;
        let mut parts = key.split('/');
        let (Some("ringswarm"), Some(run), Some(kind)) = (parts.next(), parts.next(), parts.next())
        else {
            return;
        };
        rep.run = Some(run.to_string());
        match kind {
            "down" => {
                if let Ok(Down::Tick { tick, .. }) = wire::decode::<Down>("down", &bytes) {
                    self.tick = tick;
                }
                self.last_down = Some(bytes);
            }
            "up" => self.last_up = Some(bytes),
            _ => {}
        }
    }
}

fn read(p: &std::path::Path) -> Result<String, BridgeError> {
    std::fs::read_to_string(p).map_err(|e| BridgeError::Credentials {
        path: p.display().to_string(),
        reason: e.to_string(),
    })
}

/// The rogue's TLS material, unchecked (on `tcp/` none).
fn material(o: &RogueOptions) -> Result<Option<TlsMaterial>, BridgeError> {
    if zconf::check_endpoint(&o.connect)? == ringswarm_rt::endpoint::LinkKind::Tcp {
        return Ok(None);
    }
    if let Some(b) = &o.credentials {
        return TlsMaterial::parse_bundle(&read(b)?, "--credentials").map(Some);
    }
    let ca = o
        .tls_ca
        .as_deref()
        .ok_or_else(|| BridgeError::Credentials {
            path: "--tls-ca".into(),
            reason: "a quic/ rogue needs the CA to check the hub against".into(),
        })?;
    Ok(Some(TlsMaterial {
        ca: read(ca)?,
        cert: o.tls_cert.as_deref().map(read).transpose()?,
        key: o.tls_key.as_deref().map(read).transpose()?,
    }))
}

/// Runs the rogue; a refused session is a report, not an error.
pub fn run(o: &RogueOptions) -> Result<RogueReport, BridgeError> {
    let mut rep = RogueReport {
        join: "none".into(),
        ..RogueReport::default()
    };
    let tls = material(o)?;
    let session = match zenoh::open(zconf::remote(&o.connect, tls.as_ref())?).wait() {
        Ok(s) => s,
        Err(e) => {
            rep.error = Some(e.to_string());
            return Ok(rep);
        }
    };
    rep.session = true;
    let sniff = session
        .declare_subscriber("ringswarm/**")
        .wait()
        .map_err(|e| BridgeError::zenoh("sniffing ringswarm/**", e))?;
    // learn the run from whatever flows (the hub ticks every few ms)
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut seen = Sniffed::default();
    while rep.run.is_none() && Instant::now() < deadline {
        if let Ok(Some(s)) = sniff.recv_timeout(Duration::from_millis(100)) {
            seen.note(&s, &mut rep);
        }
    }
    let Some(run) = rep.run.clone() else {
        return Ok(rep);
    };
    // ask to join as a second host
    let hello = wire::encode(
        "hello",
        &Hello {
            proto: BRIDGE_PROTO.into(),
            host: "rogue".into(),
        },
    )?;
    if let Ok(replies) = session
        .get(ringswarm_bridge::keys::welcome(&run))
        .payload(hello)
        .timeout(Duration::from_secs(1))
        .wait()
    {
        while let Ok(r) = replies.recv() {
            rep.join = if r.result().is_ok() {
                "welcome"
            } else {
                "refused"
            }
            .into();
        }
    }
    let (up, down) = (
        ringswarm_bridge::keys::up(&run),
        ringswarm_bridge::keys::down(&run),
    );
    let t0 = Instant::now();
    let alive = ringswarm_bridge::keys::alive(&run);
    let mut token = None;
    let mut round = 0u64;
    while t0.elapsed() < o.duration {
        // a token of its own on the run's alive key, withdrawn every 10 rounds (≈ 200 ms)
        round += 1;
        if round.is_multiple_of(10) {
            if token.take().is_some() {
                rep.tokens_dropped += 1;
            }
            token = session.liveliness().declare_token(&alive).wait().ok();
        }
        while let Ok(Some(s)) = sniff.try_recv() {
            seen.note(&s, &mut rep);
        }
        let states: Vec<AgentState> = o
            .ids
            .iter()
            .map(|&id| AgentState {
                id,
                tick: seen.tick.tick,
                x: 0.5,
                ..AgentState::default()
            })
            .collect();
        let forged_up = wire::encode(
            "up",
            &Up::States {
                states,
                want: u64::MAX,
            },
        )?;
        let mut next = seen.tick;
        next.tick += 1;
        let mut stop = next;
        stop.stop = 1;
        let mut msgs: Vec<(&str, Vec<u8>)> = vec![
            (&up, forged_up.clone()),
            (&up, b"\xffgarbage".to_vec()),
            (&down, b"\x00\x01garbage".to_vec()),
        ];
        for t in [next, stop] {
            let d = wire::encode(
                "down",
                &Down::Tick {
                    tick: t,
                    fields: None,
                    sectors: Vec::new(),
                },
            )?;
            msgs.push((&down, d));
        }
        if let Some(f) = &seen.last_up {
            msgs.push((&up, f.clone()));
        }
        if let Some(f) = &seen.last_down {
            msgs.push((&down, f.clone()));
        }
        for (k, m) in msgs {
            session
                .put(k, m)
                .allowed_destination(Locality::Remote)
                .wait()
                .map_err(|e| BridgeError::zenoh(format!("publishing on {k}"), e))?;
            rep.sent += 1;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    if token.take().is_some() {
        rep.tokens_dropped += 1;
    }
    Ok(rep)
}
