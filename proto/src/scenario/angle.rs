//! Angles in a scenario: radians as a number, or a string with `pi` such as `"0.4pi"`,
//! `"3pi/2"`, `"-pi"`, `"π/2"`. They are written back as plain numbers.
//!
//! The fields of the scenario stay `f64` (every caller reads radians); the [`Angle`] newtype
//! only carries the reading, through `#[serde(deserialize_with = "angle::radians")]`.

use std::f64::consts::PI;
use std::fmt;

use serde::de::{self, Deserializer, Visitor};
use serde::{Deserialize, Serialize, Serializer};

/// The forms an angle may take, as listed in error messages.
pub(super) const ANGLE_FORMS: &str = "a number in radians, or a string such as \"pi\", \
    \"-pi\", \"0.4pi\", \"0.4*pi\", \"1.5 pi\", \"pi/2\", \"3pi/2\"";

/// An angle in radians, read from a number or an angle string ([`parse_angle`]).
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd, Default)]
pub struct Angle(pub f64);

/// Parse an angle string: a plain number (radians) or `[sign][coef][*]pi[/denom]`, i.e.
/// θ = coef·π/denom with coef = ±1 when only a sign is given. Whitespace is ignored and `π`
/// stands for `pi`; `None` for anything else (including a zero or non-finite denominator).
pub fn parse_angle(text: &str) -> Option<f64> {
    let s: String = text
        .chars()
        .filter(|c| !c.is_whitespace())
        .collect::<String>()
        .to_ascii_lowercase()
        .replace('π', "pi");
    if s.is_empty() {
        return None;
    }
    let Some(at) = s.find("pi") else {
        return s.parse::<f64>().ok();
    };
    let (before, after) = (&s[..at], &s[at + 2..]);
    let finite = |t: &str| t.parse::<f64>().ok().filter(|v| v.is_finite());
    let coef = match before {
        "" | "+" => 1.0,
        "-" => -1.0,
        // "0.4*pi" or "0.4pi": a number, optionally followed by `*`.
        b => finite(b.strip_suffix('*').unwrap_or(b))?,
    };
    let denom = match after {
        "" => 1.0,
        a => finite(a.strip_prefix('/')?).filter(|d| *d != 0.0)?,
    };
    Some(coef * PI / denom)
}

impl<'de> Deserialize<'de> for Angle {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Angle, D::Error> {
        d.deserialize_any(AngleVisitor)
    }
}

impl Serialize for Angle {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_f64(self.0)
    }
}

struct AngleVisitor;

impl Visitor<'_> for AngleVisitor {
    type Value = Angle;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "an angle, {ANGLE_FORMS}")
    }

    fn visit_f64<E: de::Error>(self, v: f64) -> Result<Angle, E> {
        Ok(Angle(v))
    }

    fn visit_i64<E: de::Error>(self, v: i64) -> Result<Angle, E> {
        Ok(Angle(v as f64))
    }

    fn visit_u64<E: de::Error>(self, v: u64) -> Result<Angle, E> {
        Ok(Angle(v as f64))
    }

    fn visit_str<E: de::Error>(self, v: &str) -> Result<Angle, E> {
        parse_angle(v)
            .map(Angle)
            .ok_or_else(|| E::custom(format!("invalid angle {v:?}; accepted: {ANGLE_FORMS}")))
    }
}

/// `deserialize_with` for an `f64` field holding an angle in radians.
pub(super) fn radians<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Angle::deserialize(d).map(|a| a.0)
}
