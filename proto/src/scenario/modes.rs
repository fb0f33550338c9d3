//! `target.modes`: the multi-von-Mises target's `[[mu, k, weight], …]`, `mu` an angle.
//!
//! Each entry is read as exactly three values, so a short or long entry is an error naming
//! it; an error inside an entry names the slot (`target.modes[1].mu`, see [`FIELDS`]).

use std::fmt;

use serde::de::{self, Deserializer, IgnoredAny, SeqAccess, Visitor};
use serde::Deserialize;

use super::angle::{Angle, ANGLE_FORMS};

/// The names of an entry's three slots, in order.
pub(super) const FIELDS: [&str; 3] = ["mu", "k", "weight"];

/// `deserialize_with` for `target.modes`.
pub(super) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<[f64; 3]>, D::Error> {
    d.deserialize_seq(ModesVisitor)
}

struct ModesVisitor;

impl<'de> Visitor<'de> for ModesVisitor {
    type Value = Vec<[f64; 3]>;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a list [[mu, k, weight], …]")
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
        let mut out = Vec::new();
        while let Some(Mode(m)) = seq.next_element()? {
            out.push(m);
        }
        Ok(out)
    }
}

/// One `[mu, k, weight]` entry.
struct Mode([f64; 3]);

impl<'de> Deserialize<'de> for Mode {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Mode, D::Error> {
        d.deserialize_seq(ModeVisitor)
    }
}

struct ModeVisitor;

impl<'de> Visitor<'de> for ModeVisitor {
    type Value = Mode;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "an entry [mu, k, weight], mu an angle ({ANGLE_FORMS})")
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Mode, A::Error> {
        let wrong_len = || de::Error::custom("expected exactly 3 numbers [mu, k, weight]");
        let Angle(mu) = seq.next_element()?.ok_or_else(wrong_len)?;
        let k: f64 = seq.next_element()?.ok_or_else(wrong_len)?;
        let weight: f64 = seq.next_element()?.ok_or_else(wrong_len)?;
        if seq.next_element::<IgnoredAny>()?.is_some() {
            return Err(wrong_len());
        }
        Ok(Mode([mu, k, weight]))
    }
}
