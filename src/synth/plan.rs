//! What `vln synth` builds: the scenes, the profiles they are captured with, and the splits.
//! Read from a TOML file (configs/synth.toml for the bundled data).

use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SynthPlan {
    /// Master seed; every scene and split derives its own seed from it and its name.
    pub seed: u64,
    /// Cube face resolution of the lattice observations.
    #[serde(default = "default_face_size")]
    pub face_size: u32,
    #[serde(default = "default_spacing")]
    pub lattice_spacing: f64,
    #[serde(default = "default_resolution")]
    pub navmap_resolution: f64,
    /// Apartment size ranges for the generator.
    #[serde(default)]
    pub apartment: ApartmentPlan,
    pub splits: Vec<SplitPlan>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ApartmentPlan {
    /// Outer size ranges in metres (x and z) and the room count range.
    pub width: [f64; 2],
    pub depth: [f64; 2],
    pub rooms: [usize; 2],
}

impl Default for ApartmentPlan {
    fn default() -> Self {
        let g = super::generate::GenerateOptions::default();
        Self { width: g.width, depth: g.depth, rooms: g.rooms }
    }
}

impl ApartmentPlan {
    pub fn options(&self) -> super::generate::GenerateOptions {
        super::generate::GenerateOptions { width: self.width, depth: self.depth, rooms: self.rooms, ..Default::default() }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SplitPlan {
    /// "r2r-ce" or "rxr-ce": also names the sensor profile. A split with `from` names its own
    /// dataset ("robo-vln") and takes its source's profile.
    pub dataset: String,
    pub split: String,
    #[serde(default)]
    pub scenes: Vec<String>,
    /// Number of reference trajectories; each gets one episode per language.
    #[serde(default)]
    pub trajectories: usize,
    #[serde(default = "default_languages")]
    pub languages: Vec<String>,
    /// Accepted geodesic start-goal distance range, metres.
    #[serde(default)]
    pub min_distance: Option<f64>,
    #[serde(default)]
    pub max_distance: Option<f64>,
    /// A split derived from another dataset's split of the same name, earlier in the plan: its
    /// episodes as they are (same scenes, captures and paths), under this split's dataset and
    /// action space. Robo-VLN's episodes are R2R's paths: `from = "r2r-ce"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub from: Option<String>,
    /// The agent's action space: "discrete" (the default), "velocity" (habitat-lab's
    /// VelocityAction defaults) or "robo-vln" (Robo-VLN's velocity settings).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action_space: Option<String>,
}

impl SplitPlan {
    /// The accepted geodesic distance range (checked present when the plan was loaded).
    pub fn distance_range(&self) -> (f64, f64) {
        (self.min_distance.unwrap_or(0.0), self.max_distance.unwrap_or(f64::INFINITY))
    }

    pub fn action_space(&self) -> crate::env::ActionSpace {
        self.action_space.as_deref().and_then(crate::env::ActionSpace::by_name).unwrap_or_default()
    }
}

fn default_face_size() -> u32 {
    256
}
fn default_spacing() -> f64 {
    0.5
}
fn default_resolution() -> f64 {
    0.05
}
fn default_languages() -> Vec<String> {
    vec!["en-US".into()]
}

#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{path}: {source}")]
    Toml { path: String, source: toml::de::Error },
    #[error("{path}: {reason}")]
    Invalid { path: String, reason: String },
}

impl SynthPlan {
    pub fn load(path: &Path) -> Result<Self, PlanError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| PlanError::Io { path: p.clone(), source })?;
        let plan: SynthPlan = toml::from_str(&text).map_err(|source| PlanError::Toml { path: p.clone(), source })?;
        plan.check().map_err(|reason| PlanError::Invalid { path: p, reason })?;
        Ok(plan)
    }

    fn check(&self) -> Result<(), String> {
        for (k, s) in self.splits.iter().enumerate() {
            if let Some(name) = &s.action_space {
                if crate::env::ActionSpace::by_name(name).is_none() {
                    return Err(format!("split {}/{}: action_space `{name}`: expected \"discrete\", \"velocity\" or \"robo-vln\"", s.dataset, s.split));
                }
            }
            if let Some(from) = &s.from {
                self.check_derived(k, s, from)?;
                continue;
            }
            if crate::profile::SensorProfile::by_name(&s.dataset).is_none() {
                return Err(format!("split {}: unknown dataset `{}` (r2r-ce or rxr-ce)", s.split, s.dataset));
            }
            if s.scenes.is_empty() || s.trajectories == 0 {
                return Err(format!("split {}/{}: needs scenes and trajectories", s.dataset, s.split));
            }
            let (Some(min), Some(max)) = (s.min_distance, s.max_distance) else {
                return Err(format!("split {}/{}: needs min_distance and max_distance", s.dataset, s.split));
            };
            if min.partial_cmp(&max) != Some(std::cmp::Ordering::Less) {
                return Err(format!("split {}/{}: min_distance must be below max_distance", s.dataset, s.split));
            }
            for l in &s.languages {
                if language_from_tag(l).is_none() {
                    return Err(format!("split {}/{}: unsupported language `{l}` (en-US, hi-IN)", s.dataset, s.split));
                }
            }
        }
        let a = &self.apartment;
        if !(a.width[0] >= 4.0 && a.width[0] <= a.width[1] && a.depth[0] >= 4.0 && a.depth[0] <= a.depth[1] && a.rooms[0] >= 2 && a.rooms[0] <= a.rooms[1]) {
            return Err("[apartment] ranges must be [low, high] with width/depth >= 4 m and at least 2 rooms".into());
        }
        if !(self.lattice_spacing > 0.0 && self.lattice_spacing <= 0.5) {
            return Err("lattice_spacing must be in (0, 0.5] metres".into());
        }
        if !(self.navmap_resolution > 0.0 && self.navmap_resolution <= 0.05) {
            return Err("navmap_resolution must be in (0, 0.05] metres".into());
        }
        Ok(())
    }

    /// A split with `from`: its source comes earlier and is sampled, and nothing the source
    /// decides is set here.
    fn check_derived(&self, k: usize, s: &SplitPlan, from: &str) -> Result<(), String> {
        let name = format!("split {}/{}", s.dataset, s.split);
        if from == s.dataset {
            return Err(format!("{name}: `from` names its own dataset"));
        }
        if !self.splits[..k].iter().any(|o| o.dataset == from && o.split == s.split && o.from.is_none()) {
            return Err(format!("{name}: from = \"{from}\" needs split {from}/{} earlier in the plan (sampled, not itself derived)", s.split));
        }
        let given = [
            ("scenes", !s.scenes.is_empty()),
            ("trajectories", s.trajectories != 0),
            ("languages", s.languages != default_languages()),
            ("min_distance", s.min_distance.is_some()),
            ("max_distance", s.max_distance.is_some()),
        ];
        if let Some((field, _)) = given.iter().find(|(_, set)| *set) {
            return Err(format!("{name}: `{field}` comes from {from}/{} (a split with `from` takes its source's episodes); leave it out", s.split));
        }
        Ok(())
    }

    /// Every (scene, dataset profile) pair some split needs, in first-use order.
    pub fn captures(&self) -> Vec<(String, String)> {
        let mut out: Vec<(String, String)> = Vec::new();
        for s in &self.splits {
            for scene in &s.scenes {
                let key = (scene.clone(), s.dataset.clone());
                if !out.contains(&key) {
                    out.push(key);
                }
            }
        }
        out
    }
}

/// A seed derived from the master seed and a name, stable across platforms and versions.
pub fn derive_seed(master: u64, name: &str) -> u64 {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    h.update(master.to_le_bytes());
    h.update(name.as_bytes());
    let d = h.finalize();
    u64::from_le_bytes(d[..8].try_into().unwrap_or([0; 8]))
}

/// File name of a scene capture: `<scene_id>.<dataset>.mcap`.
pub fn capture_file_name(scene_id: &str, dataset: &str) -> String {
    format!("{scene_id}.{dataset}.mcap")
}

pub fn language_from_tag(tag: &str) -> Option<super::instructions::Language> {
    use super::instructions::Language;
    match tag {
        "en-US" => Some(Language::EnUs),
        "hi-IN" => Some(Language::HiIn),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = "seed = 1\n[[splits]]\ndataset = \"r2r-ce\"\nsplit = \"val_seen\"\nscenes = [\"a\"]\ntrajectories = 2\nmin_distance = 1.0\nmax_distance = 5.0\n";

    fn load(text: &str) -> Result<SynthPlan, PlanError> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("plan.toml");
        std::fs::write(&path, text).unwrap();
        SynthPlan::load(&path)
    }

    #[test]
    fn a_derived_split_takes_its_source_and_names_what_it_must_not_set() {
        let ok = load(&format!("{BASE}[[splits]]\ndataset = \"robo-vln\"\nsplit = \"val_seen\"\nfrom = \"r2r-ce\"\naction_space = \"robo-vln\"\n")).unwrap();
        assert!(ok.splits[1].action_space().velocity().is_some());
        assert_eq!(ok.captures(), vec![("a".to_string(), "r2r-ce".to_string())], "a derived split needs no captures of its own");
        let e = load(&format!("{BASE}[[splits]]\ndataset = \"robo-vln\"\nsplit = \"val_seen\"\nfrom = \"r2r-ce\"\ntrajectories = 3\n")).unwrap_err().to_string();
        assert!(e.contains("plan.toml") && e.contains("`trajectories`") && e.contains("robo-vln/val_seen"), "{e}");
        let e = load(&format!("{BASE}[[splits]]\ndataset = \"robo-vln\"\nsplit = \"val_unseen\"\nfrom = \"r2r-ce\"\n")).unwrap_err().to_string();
        assert!(e.contains("r2r-ce/val_unseen earlier"), "{e}");
        let e = load(&format!("{BASE}[[splits]]\ndataset = \"robo-vln\"\nsplit = \"val_seen\"\nfrom = \"r2r-ce\"\naction_space = \"joystick\"\n")).unwrap_err().to_string();
        assert!(e.contains("action_space `joystick`"), "{e}");
        let e = load(&BASE.replace("max_distance = 5.0\n", "")).unwrap_err().to_string();
        assert!(e.contains("max_distance"), "{e}");
    }
}
