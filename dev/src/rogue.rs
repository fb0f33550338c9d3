//! A rogue Zenoh client, for the security tests (`ringswarm-dev rogue`, never part of the
//! shipped binaries). It does what a foreign session on the run's network would try: connect
//! (with or without a copy of the run's credentials file), sniff `ringswarm/**` to learn the
//! run and its current tick, ask to join, and then, for a while, publish on the run's keys:
//!
//! - on `up`: forged [`Up::States`] for the remote agents at the current tick, unsealed and
//!   with a forged seal, sniffed `up` frames replayed, garbage;
//! - on `down`: forged next and stop [`Down::Tick`]s, unsealed and with a forged seal, sniffed
//!   `down` frames replayed, garbage;
//! - on `alive`: a liveliness token of its own, declared and withdrawn over and over, so the
//!   hub sees withdrawals on the key the real bridge's token lives on ([`ringswarm_bridge::watch`]).
//!
//! It prints one JSON line saying what it managed ([`RogueReport`]). None of it may move an
//! agent: the hub and the remote bridge open only frames sealed with the key of the one join
//! ([`ringswarm_bridge::seal`]).
use ringswarm_bridge::creds::Credentials;
use ringswarm_bridge::seal::HEADER;
use ringswarm_bridge::wire::{self, Down, Hello, Up, BRIDGE_PROTO};
use ringswarm_bridge::{zconf, BridgeError};
use ringswarm_proto::msg::{AgentState, Tick};
use std::path::PathBuf;
use std::time::{Duration, Instant};
use zenoh::sample::Locality;
use zenoh::Wait;

/// What `ringswarm-bridge rogue` is told.
#[derive(Debug, Clone)]
pub struct RogueOptions {
    pub connect: String,
    pub credentials: Option<PathBuf>,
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

fn forged_seal(payload: &[u8]) -> Vec<u8> {
    let mut out = vec![0xA5u8; HEADER];
    out[..8].copy_from_slice(&(u64::MAX / 2).to_le_bytes());
    out.extend_from_slice(payload);
    out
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
                // the seal is not secret-shaped: the payload behind it is plain
                if let Some(Ok(Down::Tick { tick, .. })) =
                    bytes.get(HEADER..).map(|p| wire::decode::<Down>("down", p))
                {
                    self.tick = tick;
                }
                self.last_down = Some(bytes);
            }
            "up" => self.last_up = Some(bytes),
            _ => {}
        }
    }
}

/// Runs the rogue; a refused session is a report, not an error.
pub fn run(o: &RogueOptions) -> Result<RogueReport, BridgeError> {
    let mut rep = RogueReport {
        join: "none".into(),
        ..RogueReport::default()
    };
    let creds = o
        .credentials
        .as_deref()
        .map(Credentials::load)
        .transpose()?;
    let session = match zenoh::open(zconf::remote(&o.connect, creds.as_ref())?).wait() {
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
            (&up, forged_seal(&forged_up)),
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
            msgs.push((&down, forged_seal(&d)));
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
