//! What crosses the Zenoh hop, encoded with the project's codec (`proto::codec`, bincode 2:
//! `f64` travels bit for bit, which keeps lock-step across hosts equal to in-process).
use ringswarm_proto::codec;
use ringswarm_proto::msg::{AgentState, FieldsHeader, MissionFields, SectorEntry, Tick};
use serde::{de::DeserializeOwned, Deserialize, Serialize};

use crate::BridgeError;

/// The bridge protocol's version: a remote bridge of another version is refused.
pub const BRIDGE_PROTO: &str = "ringswarm-bridge/5";

/// A remote bridge asking to join (the payload of its `welcome` query).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Hello {
    pub proto: String,
    /// The remote host's name, recorded in the run's outputs.
    pub host: String,
}

/// The hub's answer: what the remote bridge needs to create the services as the coordinator
/// did, and the agents its host is to run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Welcome {
    pub proto: String,
    pub run: String,
    pub n_agents: u32,
    pub sectors: u32,
    pub grid: u32,
    /// The mission-parameter blob (an `AgentConfig`) as the coordinator published it: all
    /// the remote agents are told.
    pub params: Vec<u8>,
    /// The run's scenario as TOML, for the remote host's launcher (it supervises its agents
    /// with the run's timing); never handed to an agent.
    pub scenario_toml: String,
    /// Agent ids the remote host runs.
    pub agents: Vec<u32>,
}

/// One sector's snapshot: its index, the tick in its header, its entries.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SectorSnap {
    pub s: u32,
    pub tick: u64,
    pub entries: Vec<SectorEntry>,
}

/// The mission fields as the iceoryx2 sample carries them: header and 4·M values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FieldsSnap {
    pub header: FieldsHeader,
    pub data: Vec<f64>,
}

impl FieldsSnap {
    /// Rebuilds [`MissionFields`] the way an agent does from its sample.
    pub(crate) fn to_fields(&self) -> MissionFields {
        MissionFields::from_sample(&self.header, &self.data)
    }
}

/// Hub → remote hosts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Down {
    /// A tick with what the coordinator published before it: new fields, if any, and the
    /// snapshots of the sectors the remote host asked for.
    Tick {
        tick: Tick,
        fields: Option<FieldsSnap>,
        sectors: Vec<SectorSnap>,
    },
    /// After the stop: the hub has the host's exit reports, so the remote bridge may end (a
    /// session that ends right after its last message can take that message with it).
    ExitsTaken,
}

/// Remote host → hub.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Up {
    /// States the host's agents published, and the sectors (a 64-bit set) they need from now
    /// on.
    States { states: Vec<AgentState>, want: u64 },
    /// Agents whose process is gone on that host: the hub drops their iceoryx2 nodes, so the
    /// coordinator finds them dead as it would a local agent.
    Gone { ids: Vec<u32> },
    /// After the stop: the host's agents' exit reports (one JSON line each, as the host's
    /// launcher got them), so the run's outputs count the remote agents too.
    Exits { lines: Vec<String> },
}

/// Encodes a message (frame limit: 4 MiB).
pub fn encode<T: Serialize>(what: &'static str, v: &T) -> Result<Vec<u8>, BridgeError> {
    let mut out = Vec::new();
    codec::encode_frame_into(v, &mut out).map_err(|source| BridgeError::Codec { what, source })?;
    Ok(out)
}

/// Decodes a whole message; trailing bytes or anything malformed is an error.
pub fn decode<T: DeserializeOwned>(what: &'static str, b: &[u8]) -> Result<T, BridgeError> {
    codec::decode_frame(b).map_err(|source| BridgeError::Codec { what, source })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tick_round_trips_bit_for_bit() {
        let e = SectorEntry {
            id: 3,
            flags: 0,
            x: -0.1f64.next_up(),
            mass: 7,
            v_world: 1e-300,
        };
        let d = Down::Tick {
            tick: Tick {
                tick: 9,
                ..Tick::default()
            },
            fields: None,
            sectors: vec![SectorSnap {
                s: 2,
                tick: 9,
                entries: vec![e],
            }],
        };
        let b = encode("down", &d).expect("encodes");
        assert_eq!(decode::<Down>("down", &b).expect("decodes"), d);
        // a truncated message is refused, not half-decoded
        assert!(decode::<Down>("down", &b[..b.len() - 1]).is_err());
    }

    #[test]
    fn short_fields_stay_unusable() {
        let f = FieldsSnap {
            header: FieldsHeader {
                grid: 4,
                ..FieldsHeader::default()
            },
            data: vec![0.0; 15],
        };
        let m = f.to_fields();
        assert_eq!(m.vd.len(), 15);
        assert!(m.pd.is_empty());
        let ok = FieldsSnap {
            data: (0..16).map(f64::from).collect(),
            ..f
        };
        let m = ok.to_fields();
        assert_eq!(m.jd, vec![12.0, 13.0, 14.0, 15.0]);
    }
}
