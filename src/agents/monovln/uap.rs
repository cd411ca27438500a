//! Uncertainty-aware active perception (monoVLN Sec. 3.7): *when* to look is directional
//! novelty (the predicted node lies outside +-30 degrees of every direction already viewed at
//! the current node) and low confidence (the planner's class-normalised entropy
//! H(p) / log N exceeds tau); *where* to look is the predicted node's direction. Table 5's
//! variants: a turn on the spot before navigating, a full turn at every step, and a random
//! direction instead of the predicted node's.

use crate::geometry::wrap_angle;

/// Sec. 3.7: "any orientation outside the +-30 degree range of already viewed directions".
pub const OBSERVED_SECTOR_DEG: f64 = 30.0;
/// Fig. 5's best thresholds: 0.5 without the initial rotation, 0.75 with it.
pub const TAU_WITHOUT_INITIAL_ROTATION: f64 = 0.5;
pub const TAU_WITH_INITIAL_ROTATION: f64 = 0.75;

/// What the agent does beyond its forward view at a planning step (Table 5's rows).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActivePerception {
    /// No extra views ("w/o UAP").
    None,
    /// The rule of Sec. 3.7, looking at the predicted node ("ours").
    Uap,
    /// The same rule, looking at a random direction ("random view").
    RandomView,
    /// A full turn on the spot at every planning step ("rotate 360").
    Rotate360,
}

impl ActivePerception {
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "none" => Some(Self::None),
            "uap" => Some(Self::Uap),
            "random-view" => Some(Self::RandomView),
            "rotate-360" => Some(Self::Rotate360),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Uap => "uap",
            Self::RandomView => "random-view",
            Self::Rotate360 => "rotate-360",
        }
    }

    /// Whether the rule of Sec. 3.7 decides when to look.
    pub fn uses_rule(self) -> bool {
        matches!(self, Self::Uap | Self::RandomView)
    }
}

/// H(p) / log N over the candidates with nonzero probability mass possible: `probs` are the
/// planner's probabilities over its entries (masked entries 0 and not counted in N). With one
/// candidate or none there is no uncertainty (0).
pub fn normalised_entropy(probs: &[f64]) -> f64 {
    let n = probs.iter().filter(|p| p.is_finite() && **p > 0.0).count();
    if n <= 1 {
        return 0.0;
    }
    let h: f64 = probs.iter().filter(|p| p.is_finite() && **p > 0.0).map(|p| -p * p.ln()).sum();
    h / (n as f64).ln()
}

/// Whether `direction` (a heading, radians) is outside +-30 degrees of every viewed heading.
pub fn directionally_novel(direction: f64, viewed: &[f64]) -> bool {
    let sector = OBSERVED_SECTOR_DEG.to_radians();
    viewed.iter().all(|&v| wrap_angle(direction - v).abs() > sector + 1e-9)
}

/// The rule: look when the target direction is novel and the normalised entropy exceeds tau.
pub fn should_look(direction: Option<f64>, viewed: &[f64], probs: &[f64], tau: f64) -> bool {
    match direction {
        Some(d) => directionally_novel(d, viewed) && normalised_entropy(probs) > tau,
        // STOP has no direction to look in
        None => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entropy_is_normalised_over_the_live_candidates() {
        assert_eq!(normalised_entropy(&[1.0, 0.0, 0.0]), 0.0);
        assert!((normalised_entropy(&[0.5, 0.5, 0.0]) - 1.0).abs() < 1e-12);
        assert!((normalised_entropy(&[0.25; 4]) - 1.0).abs() < 1e-12);
        let e = normalised_entropy(&[0.9, 0.05, 0.05]);
        assert!(e > 0.0 && e < 0.5, "{e}");
        assert_eq!(normalised_entropy(&[]), 0.0);
    }

    #[test]
    fn novelty_is_outside_thirty_degrees_of_every_viewed_direction() {
        let d = |x: f64| x.to_radians();
        assert!(!directionally_novel(d(29.0), &[0.0]));
        assert!(directionally_novel(d(31.0), &[0.0]));
        assert!(!directionally_novel(d(-170.0), &[d(175.0)]), "the sector wraps at 180 degrees");
        assert!(directionally_novel(d(90.0), &[d(0.0), d(180.0)]));
        assert!(directionally_novel(d(0.0), &[]), "nothing viewed: everything is novel");
    }

    #[test]
    fn the_rule_fires_exactly_when_both_conditions_hold() {
        let viewed = [0.0];
        let uncertain = [0.4, 0.35, 0.25];
        let certain = [0.98, 0.01, 0.01];
        let tau = 0.5;
        assert!(normalised_entropy(&uncertain) > tau && normalised_entropy(&certain) < tau);
        let novel = Some(100f64.to_radians());
        let seen = Some(20f64.to_radians());
        // both: look
        assert!(should_look(novel, &viewed, &uncertain, tau));
        // only one of the two, or neither: do not
        assert!(!should_look(novel, &viewed, &certain, tau));
        assert!(!should_look(seen, &viewed, &uncertain, tau));
        assert!(!should_look(seen, &viewed, &certain, tau));
        // STOP: no direction
        assert!(!should_look(None, &viewed, &uncertain, tau));
        // tau = 1 never fires (Fig. 5: "no replanning occurs"), tau = 0 whenever novel
        assert!(!should_look(novel, &viewed, &[0.5, 0.5], 1.0));
        assert!(should_look(novel, &viewed, &certain, 0.0));
        // exhaustive over a grid of directions and confidences
        for deg in (-180..180).step_by(5) {
            for &p0 in &[0.34, 0.5, 0.7, 0.9, 0.99] {
                let probs = [p0, (1.0 - p0) / 2.0, (1.0 - p0) / 2.0];
                let dir = (deg as f64).to_radians();
                let want = directionally_novel(dir, &viewed) && normalised_entropy(&probs) > tau;
                assert_eq!(should_look(Some(dir), &viewed, &probs, tau), want, "{deg} {p0}");
                assert_eq!(want, (deg as f64).abs() > 30.0 && normalised_entropy(&probs) > tau);
            }
        }
    }
}
