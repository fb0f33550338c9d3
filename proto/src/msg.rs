//! Messages between agents and the coordinator (ARCHITECTURE.md, "iceoryx2 services").
//!
//! Fixed-size messages are `#[repr(C)]` plain data so a shared-memory transport can send them
//! zero-copy; the mission fields are grid-sized arrays and travel as a slice (or a blackboard).
//!
//! The fixed-size messages also derive serde: the Unix-socket transport carries them in bincode
//! frames ([`crate::frame`]); the derive does not change their layout.
//!
//! The `#[type_name]` strings are the type identity iceoryx2 checks when an agent opens a
//! service the coordinator created: a process built from a different layout fails to open
//! (`IncompatibleTypes`) instead of misreading shared memory. Bump the `/vN` suffix whenever a
//! layout changes.
use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

/// Bit flags carried by [`AgentState::flags`] and [`SectorEntry::flags`].
pub mod flags {
    /// The agent missed the tick deadline; its last state is being reused.
    pub const STALE: u32 = 1;
    /// The agent has just (re)joined and its mass coordinate is a guess.
    pub const JOINING: u32 = 2;
}

/// What an agent publishes every tick: its own position and mass-coordinate estimate.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, serde::Serialize, serde::Deserialize,
)]
#[type_name("ringswarm::AgentState/v1")]
pub struct AgentState {
    pub id: u32,
    pub flags: u32,
    /// Tick at which `x` is valid.
    pub tick: u64,
    /// Position x_i(tick), in [−π, π).
    pub x: f64,
    /// Mass-coordinate estimate n_i: agents counter-clockwise between the cut and i (§4).
    pub mass: i64,
}

/// One agent as the world's sensing reports it, inside a sector snapshot.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, serde::Serialize, serde::Deserialize,
)]
#[type_name("ringswarm::SectorEntry/v1")]
pub struct SectorEntry {
    pub id: u32,
    pub flags: u32,
    pub x: f64,
    pub mass: i64,
    /// The agent's world velocity w Σ_j f(d_ij) + d(x_i, t): read by that agent's plant only.
    pub v_world: f64,
}

/// The clock's tick broadcast: lock-step ⇒ "states of tick `tick` are in, step now".
#[repr(C)]
#[derive(
    Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, serde::Serialize, serde::Deserialize,
)]
#[type_name("ringswarm::Tick/v1")]
pub struct Tick {
    pub tick: u64,
    /// Scenario time t = tick · dt.
    pub t: f64,
    pub n_live: u32,
    /// Non-zero asks agents to stop cleanly.
    pub stop: u32,
    /// Version of the mission fields valid for this tick.
    pub fields_version: u64,
    /// Wall clock at publication, ns since the Unix epoch (free mode: publish→use latency).
    pub sent_ns: u64,
}

/// `collect_states` tick that accepts a state of any tick (free-running mode drains whatever
/// is newest).
pub const ANY_TICK: u64 = u64::MAX - 1;

/// Wall clock now, ns since the Unix epoch (0 if the clock is before it).
pub fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// User header of the `fields` slice sample: the scalar part of [`MissionFields`]. The payload
/// is the four grid arrays concatenated (`vd`, `fhat_rhod`, `pd`, `jd`, each `grid` long), so
/// one fixed service carries fields of any grid size chosen at creation.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, serde::Serialize, serde::Deserialize,
)]
#[type_name("ringswarm::FieldsHeader/v1")]
pub struct FieldsHeader {
    pub version: u64,
    pub tick: u64,
    /// The cut x_c.
    pub x_c: f64,
    pub n_live: u32,
    /// Length of each of the four arrays in the payload.
    pub grid: u32,
}

/// User header of a byte-blob sample (the mission parameters): the length the writer meant,
/// so a reader can tell a truncated slice from a complete one.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("ringswarm::BlobHeader/v1")]
pub struct BlobHeader {
    pub len: u64,
}

/// The mission's grid fields (ARCHITECTURE.md, "The per-agent law"), republished when they change.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MissionFields {
    pub version: u64,
    pub tick: u64,
    /// The cut x_c.
    pub x_c: f64,
    /// N_live the fields were scaled for.
    pub n_live: u32,
    /// V^d = f̃ ∗ ρ^d.
    pub vd: Vec<f64>,
    /// f̂ ∗ ρ^d.
    pub fhat_rhod: Vec<f64>,
    /// P^d(x) = ∫_{x_c}^{x} ρ^d.
    pub pd: Vec<f64>,
    /// J^d, the target's mass flux.
    pub jd: Vec<f64>,
}

/// Why a received field sample was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FieldError {
    #[error("mission fields: grid size {got}, expected {expected}")]
    GridSize { got: usize, expected: usize },
    #[error("mission fields: non-finite value in {field} at index {index}")]
    NonFinite { field: &'static str, index: usize },
    #[error("mission fields: stale version {got}, not newer than the applied {applied}")]
    Stale { got: u64, applied: u64 },
    #[error("mission fields: cut x_c = {0} outside [-pi, pi)")]
    Cut(f64),
}

impl MissionFields {
    /// Rebuilds the fields from a `fields` sample: header `h` and the payload, the four grid
    /// arrays concatenated. A payload that is not 4·grid long is passed on as an unusable sample
    /// (everything in `vd`, the rest empty), so the reader's [`MissionFields::validate`] rejects
    /// and counts it like any other corrupted field.
    pub fn from_sample(h: &FieldsHeader, data: &[f64]) -> MissionFields {
        let g = h.grid as usize;
        let (vd, fhat_rhod, pd, jd) = if g > 0 && data.len() == 4 * g {
            (
                data[..g].to_vec(),
                data[g..2 * g].to_vec(),
                data[2 * g..3 * g].to_vec(),
                data[3 * g..].to_vec(),
            )
        } else {
            (data.to_vec(), Vec::new(), Vec::new(), Vec::new())
        };
        MissionFields {
            version: h.version,
            tick: h.tick,
            x_c: h.x_c,
            n_live: h.n_live,
            vd,
            fhat_rhod,
            pd,
            jd,
        }
    }

    /// Accepts a sample only if every array has the grid's size, all values are finite and the
    /// version is newer than the one already applied (an equal version is a duplicate or a forgery).
    pub fn validate(&self, grid: usize, applied_version: Option<u64>) -> Result<(), FieldError> {
        if let Some(a) = applied_version {
            if self.version <= a {
                return Err(FieldError::Stale {
                    got: self.version,
                    applied: a,
                });
            }
        }
        if !(self.x_c.is_finite()
            && (-std::f64::consts::PI..std::f64::consts::PI).contains(&self.x_c))
        {
            return Err(FieldError::Cut(self.x_c));
        }
        for (name, v) in [
            ("vd", &self.vd),
            ("fhat_rhod", &self.fhat_rhod),
            ("pd", &self.pd),
            ("jd", &self.jd),
        ] {
            if v.len() != grid {
                return Err(FieldError::GridSize {
                    got: v.len(),
                    expected: grid,
                });
            }
            if let Some(index) = v.iter().position(|x| !x.is_finite()) {
                return Err(FieldError::NonFinite { field: name, index });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ok_fields() -> MissionFields {
        MissionFields {
            version: 3,
            vd: vec![0.0; 8],
            fhat_rhod: vec![0.0; 8],
            pd: vec![0.0; 8],
            jd: vec![0.0; 8],
            ..Default::default()
        }
    }

    #[test]
    fn bad_fields_are_rejected() {
        assert!(ok_fields().validate(8, Some(2)).is_ok());
        // an equal version is a duplicate (or a forgery), not news
        assert!(matches!(
            ok_fields().validate(8, Some(3)),
            Err(FieldError::Stale { .. })
        ));
        assert!(matches!(
            ok_fields().validate(16, None),
            Err(FieldError::GridSize { .. })
        ));
        assert!(matches!(
            ok_fields().validate(8, Some(4)),
            Err(FieldError::Stale { .. })
        ));
        let mut f = ok_fields();
        f.pd[5] = f64::NAN;
        assert!(matches!(
            f.validate(8, None),
            Err(FieldError::NonFinite {
                field: "pd",
                index: 5
            })
        ));
    }
}
