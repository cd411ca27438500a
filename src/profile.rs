//! Sensor and action profiles, as the VLN-CE and ETPNav task configs define them. A profile is
//! stored in every scene capture and episodes file; nothing downstream assumes one.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SensorProfile {
    /// "r2r-ce" or "rxr-ce" for the built-in profiles.
    pub name: String,
    pub rgb_width: u32,
    pub rgb_height: u32,
    pub depth_width: u32,
    pub depth_height: u32,
    /// Horizontal field of view of both cameras, degrees.
    pub hfov_deg: f64,
    /// Camera height above the agent's base, metres.
    pub sensor_height: f64,
    pub min_depth: f64,
    pub max_depth: f64,
    /// Depth as the agent receives it: "normalized" (0..1 over min..max, Habitat's
    /// `NORMALIZE_DEPTH: True`) or "metres".
    pub depth_unit: String,
    pub turn_angle_deg: f64,
    pub forward_step: f64,
    pub agent_radius: f64,
    pub agent_height: f64,
    /// Habitat's `allow_sliding`: blocked steps slide along walls.
    pub allow_sliding: bool,
}

impl SensorProfile {
    /// R2R-CE as VLN-CE configures it (vlnce_task.yaml).
    pub fn r2r_ce() -> Self {
        Self {
            name: "r2r-ce".into(),
            rgb_width: 224,
            rgb_height: 224,
            depth_width: 256,
            depth_height: 256,
            hfov_deg: 90.0,
            sensor_height: 1.25,
            min_depth: 0.0,
            max_depth: 10.0,
            depth_unit: "normalized".into(),
            turn_angle_deg: 15.0,
            forward_step: 0.25,
            agent_radius: 0.1,
            agent_height: 1.5,
            allow_sliding: true,
        }
    }

    /// RxR-CE as ETPNav evaluates it.
    pub fn rxr_ce() -> Self {
        Self {
            name: "rxr-ce".into(),
            rgb_width: 224,
            rgb_height: 224,
            depth_width: 256,
            depth_height: 256,
            hfov_deg: 63.0,
            sensor_height: 0.88,
            min_depth: 0.0,
            max_depth: 10.0,
            depth_unit: "normalized".into(),
            turn_angle_deg: 30.0,
            forward_step: 0.25,
            agent_radius: 0.18,
            agent_height: 0.88,
            allow_sliding: false,
        }
    }

    pub fn by_name(name: &str) -> Option<Self> {
        match name {
            "r2r-ce" | "r2r" => Some(Self::r2r_ce()),
            "rxr-ce" | "rxr" => Some(Self::rxr_ce()),
            _ => None,
        }
    }

    /// The settings a replay can run with: every number finite and in a range where the motion
    /// and the cameras make sense (a zero turn angle would make a turning agent spin forever;
    /// image sizes bound what a view allocates).
    pub fn check(&self) -> Result<(), String> {
        const MAX_IMAGE: u32 = 4096;
        for (what, v) in [("rgb_width", self.rgb_width), ("rgb_height", self.rgb_height), ("depth_width", self.depth_width), ("depth_height", self.depth_height)] {
            if v == 0 || v > MAX_IMAGE {
                return Err(format!("{what} {v} is outside 1..={MAX_IMAGE}"));
            }
        }
        let in_range = |what: &str, v: f64, lo: f64, hi: f64, lo_open: bool| {
            let ok = v.is_finite() && if lo_open { v > lo } else { v >= lo } && v <= hi;
            if ok { Ok(()) } else { Err(format!("{what} {v} is outside {}{lo}, {hi}]", if lo_open { "(" } else { "[" })) }
        };
        in_range("hfov_deg", self.hfov_deg, 0.0, 179.0, true)?;
        in_range("turn_angle_deg", self.turn_angle_deg, 0.0, 180.0, true)?;
        in_range("forward_step", self.forward_step, 0.0, 5.0, true)?;
        in_range("sensor_height", self.sensor_height, 0.0, 10.0, false)?;
        in_range("agent_radius", self.agent_radius, 0.0, 2.0, false)?;
        in_range("agent_height", self.agent_height, 0.0, 10.0, false)?;
        in_range("min_depth", self.min_depth, 0.0, 1000.0, false)?;
        in_range("max_depth", self.max_depth, 0.0, 1000.0, true)?;
        if self.min_depth >= self.max_depth {
            return Err(format!("min_depth {} is not below max_depth {}", self.min_depth, self.max_depth));
        }
        if !matches!(self.depth_unit.as_str(), "normalized" | "metres") {
            return Err(format!("depth_unit `{}`: expected \"normalized\" or \"metres\"", self.depth_unit));
        }
        Ok(())
    }

    pub fn turn_angle(&self) -> f64 {
        self.turn_angle_deg.to_radians()
    }

    pub fn hfov(&self) -> f64 {
        self.hfov_deg.to_radians()
    }
}

/// A monocular RGB-D camera (monoVLN, seed 004): one forward view per observation, served from
/// the capture's cube maps like the panorama's views. monoVLN Sec. 4.1 states the horizontal
/// field of view per dataset (R2R-CE 90 degrees, RxR-CE 63 degrees) and Sec. 3.1 the action
/// space (15-degree turns, 0.25 m steps); it states no image size and no sensor height, so those
/// are the dataset's own (VLN-CE's task configs), which the captures were rendered with.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MonocularProfile {
    /// The dataset profile it belongs to ("r2r-ce", "rxr-ce").
    pub dataset: String,
    pub hfov_deg: f64,
    pub rgb_width: u32,
    pub rgb_height: u32,
    pub depth_width: u32,
    pub depth_height: u32,
    pub sensor_height: f64,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MonocularError {
    #[error("no monocular profile for dataset profile `{0}` (monoVLN states R2R-CE and RxR-CE only)")]
    Unknown(String),
    #[error("the monocular camera of `{dataset}` sits {want} m above the floor but the captures were rendered at {have} m: a cube map cannot serve another camera height")]
    SensorHeight { dataset: String, want: f64, have: f64 },
}

impl MonocularProfile {
    /// monoVLN Sec. 4.1: "The camera's FOV is 90 degrees" (R2R-CE), "63 degrees" (RxR-CE).
    pub const R2R_HFOV_DEG: f64 = 90.0;
    pub const RXR_HFOV_DEG: f64 = 63.0;

    /// The monocular camera of a dataset profile (by its name).
    pub fn for_dataset(profile: &SensorProfile) -> Result<Self, MonocularError> {
        let hfov_deg = match profile.name.as_str() {
            "r2r-ce" | "r2r" => Self::R2R_HFOV_DEG,
            "rxr-ce" | "rxr" => Self::RXR_HFOV_DEG,
            other => return Err(MonocularError::Unknown(other.to_string())),
        };
        let builtin = SensorProfile::by_name(&profile.name).ok_or_else(|| MonocularError::Unknown(profile.name.clone()))?;
        let m = MonocularProfile {
            dataset: builtin.name.clone(),
            hfov_deg,
            rgb_width: builtin.rgb_width,
            rgb_height: builtin.rgb_height,
            depth_width: builtin.depth_width,
            depth_height: builtin.depth_height,
            sensor_height: builtin.sensor_height,
        };
        m.check_serves(profile)?;
        Ok(m)
    }

    /// Whether views of captures made with `profile` can be this camera: any heading, field of
    /// view and size reproject from a cube map, the camera's height does not.
    pub fn check_serves(&self, profile: &SensorProfile) -> Result<(), MonocularError> {
        if (self.sensor_height - profile.sensor_height).abs() > 1e-6 {
            return Err(MonocularError::SensorHeight { dataset: self.dataset.clone(), want: self.sensor_height, have: profile.sensor_height });
        }
        Ok(())
    }

    pub fn hfov(&self) -> f64 {
        self.hfov_deg.to_radians()
    }

    /// Whether the dataset's own cameras are this one (then the replay's forward view is it).
    pub fn same_camera(&self, profile: &SensorProfile) -> bool {
        (self.hfov_deg - profile.hfov_deg).abs() < 1e-9
            && (self.rgb_width, self.rgb_height, self.depth_width, self.depth_height) == (profile.rgb_width, profile.rgb_height, profile.depth_width, profile.depth_height)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_profiles_pass_and_degenerate_ones_fail_naming_the_field() {
        SensorProfile::r2r_ce().check().unwrap();
        SensorProfile::rxr_ce().check().unwrap();
        let mut p = SensorProfile::r2r_ce();
        p.turn_angle_deg = 0.0;
        assert!(p.check().unwrap_err().contains("turn_angle_deg"));
        let mut p = SensorProfile::r2r_ce();
        p.rgb_width = 1 << 20;
        assert!(p.check().unwrap_err().contains("rgb_width"));
        let mut p = SensorProfile::r2r_ce();
        p.forward_step = f64::NAN;
        assert!(p.check().unwrap_err().contains("forward_step"));
        let mut p = SensorProfile::r2r_ce();
        p.min_depth = 20.0;
        assert!(p.check().unwrap_err().contains("min_depth"));
    }

    #[test]
    fn monocular_profiles_take_the_papers_fov_and_the_datasets_camera() {
        let r2r = MonocularProfile::for_dataset(&SensorProfile::r2r_ce()).unwrap();
        assert_eq!((r2r.hfov_deg, r2r.rgb_width, r2r.depth_width, r2r.sensor_height), (90.0, 224, 256, 1.25));
        assert!(r2r.same_camera(&SensorProfile::r2r_ce()));
        let rxr = MonocularProfile::for_dataset(&SensorProfile::rxr_ce()).unwrap();
        assert_eq!((rxr.hfov_deg, rxr.sensor_height), (63.0, 0.88));
        let mut other = SensorProfile::r2r_ce();
        other.name = "robo-vln".into();
        assert!(MonocularProfile::for_dataset(&other).unwrap_err().to_string().contains("robo-vln"));
        let mut low = SensorProfile::r2r_ce();
        low.sensor_height = 0.5;
        let e = MonocularProfile::for_dataset(&low).unwrap_err().to_string();
        assert!(e.contains("1.25") && e.contains("0.5"), "{e}");
    }
}
