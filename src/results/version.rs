//! The results format's version: "MAJOR.MINOR". A reader accepts any minor of its major (minor
//! versions only add fields) and refuses another major with a message that says what to do.

use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::fmt;

/// The version this vln writes. 1.1 added a velocity episode's `velocity_commands` to the
/// records and the `paper_metrics` / `table_notes` keys of a summary's `agent_stats`; 1.2 the
/// `shard` of run.json and summary.json, a merged summary's `merged_from` and a summary's `runtime`.
pub const FORMAT_MAJOR: u32 = 1;
pub const FORMAT_MINOR: u32 = 2;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FormatVersion {
    pub major: u32,
    pub minor: u32,
}

impl FormatVersion {
    pub const CURRENT: FormatVersion = FormatVersion { major: FORMAT_MAJOR, minor: FORMAT_MINOR };
}

impl Default for FormatVersion {
    fn default() -> Self {
        Self::CURRENT
    }
}

impl fmt::Display for FormatVersion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{}", self.major, self.minor)
    }
}

impl Serialize for FormatVersion {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for FormatVersion {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let text = String::deserialize(d)?;
        let parsed = text.split_once('.').and_then(|(a, b)| Some(FormatVersion { major: a.parse().ok()?, minor: b.parse().ok()? }));
        let v = parsed.ok_or_else(|| serde::de::Error::custom(format!("format_version `{text}` is not MAJOR.MINOR")))?;
        if v.major != FORMAT_MAJOR {
            return Err(serde::de::Error::custom(format!(
                "results format {v} is not readable by this vln (it reads {FORMAT_MAJOR}.x); use the vln version that wrote it (see docs/results.md)"
            )));
        }
        Ok(v)
    }
}

impl schemars::JsonSchema for FormatVersion {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "FormatVersion".into()
    }

    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({
            "type": "string",
            "pattern": "^1\\.[0-9]+$",
            "description": "Results format version MAJOR.MINOR; readers refuse another major."
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_refuses_another_major() {
        let json = serde_json::to_string(&FormatVersion::CURRENT).unwrap();
        assert_eq!(json, format!("\"{FORMAT_MAJOR}.{FORMAT_MINOR}\""));
        assert_eq!(serde_json::from_str::<FormatVersion>(&json).unwrap(), FormatVersion::CURRENT);
        assert_eq!(serde_json::from_str::<FormatVersion>("\"1.7\"").unwrap(), FormatVersion { major: 1, minor: 7 });
        let e = serde_json::from_str::<FormatVersion>("\"2.0\"").unwrap_err().to_string();
        assert!(e.contains("2.0") && e.contains("1.x"), "{e}");
        assert!(serde_json::from_str::<FormatVersion>("\"one\"").is_err());
    }
}
