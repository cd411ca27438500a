//! Agents by name (as habitat-lab's registry registers tasks and agents): each pipeline module
//! declares one [`AgentSpec`]: its options, the model contracts it loads, and how to build
//! its factory. Adding a pipeline is its module plus one line in [`AGENTS`].

use super::{AgentError, AgentFactory, BuildContext};
use crate::models::Contract;

/// One option of an agent: key, default (as written in a config) and what it does.
#[derive(Debug, Clone, Copy)]
pub struct OptionSpec {
    pub key: &'static str,
    pub default: &'static str,
    pub about: &'static str,
}

/// A registered agent.
pub struct AgentSpec {
    pub name: &'static str,
    pub about: &'static str,
    /// Its options in groups: a variant lists its own, then its backbone's.
    pub options: &'static [&'static [OptionSpec]],
    /// The contracts of the models it loads beyond the shared encoders.
    pub contracts: &'static [&'static [Contract]],
    pub build: fn(&toml::Table, &BuildContext) -> Result<Box<dyn AgentFactory>, AgentError>,
}

impl AgentSpec {
    pub fn option_keys(&self) -> impl Iterator<Item = &'static str> + '_ {
        self.options.iter().flat_map(|g| g.iter().map(|o| o.key))
    }
}

/// Every agent `vln` can run.
pub const AGENTS: &[&AgentSpec] = &[
    &super::reference::ORACLE,
    &super::reference::RANDOM,
    &super::reference::FORWARD,
    &super::etpnav::AGENT,
    &super::mvtopo::AGENT,
    &super::fild::AGENT,
    &super::ovlmap::AGENT,
    &super::smart::AGENT,
    &super::monovln::AGENT,
];

pub fn find(name: &str) -> Option<&'static AgentSpec> {
    AGENTS.iter().copied().find(|a| a.name == name)
}

pub fn names() -> Vec<&'static str> {
    AGENTS.iter().map(|a| a.name).collect()
}

/// Build the agent `name` with `options` (its `[agent]` table without `name`): an unknown
/// agent lists the registered ones, an option the agent does not declare lists its options.
pub fn build(name: &str, options: &toml::Table, ctx: &BuildContext) -> Result<Box<dyn AgentFactory>, AgentError> {
    let spec = find(name).ok_or_else(|| AgentError::Unknown { name: name.into(), known: names().join(", ") })?;
    for k in options.keys() {
        if !spec.option_keys().any(|o| o == k) {
            let known: Vec<&str> = spec.option_keys().collect();
            let reason = if known.is_empty() { format!("agent `{name}` takes no options") } else { format!("agent `{name}` has no such option (its options: {})", known.join(", ")) };
            return Err(AgentError::Option { key: k.clone(), reason });
        }
    }
    (spec.build)(options, ctx)
}

/// Every contract a model file may declare: the shared encoders' and every agent's.
pub fn contracts() -> Vec<&'static Contract> {
    let mut out: Vec<&'static Contract> = super::perception::contracts::CONTRACTS.iter().collect();
    for a in AGENTS {
        for group in a.contracts {
            for c in group.iter() {
                if !out.iter().any(|o| o.name == c.name) {
                    out.push(c);
                }
            }
        }
    }
    out
}

pub fn contract(name: &str) -> Option<&'static Contract> {
    contracts().into_iter().find(|c| c.name == name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_unknown_names_list_the_agents() {
        let mut n = names();
        n.sort();
        n.dedup();
        assert_eq!(n.len(), AGENTS.len());
        let e = build("nope", &toml::Table::new(), &BuildContext::new(1, 0)).err().unwrap().to_string();
        assert!(e.contains("nope") && e.contains("etpnav") && e.contains("fild-nav"), "{e}");
        let mut o = toml::Table::new();
        o.insert("stop_radius".into(), toml::Value::Float(1.0));
        let e = build("oracle", &o, &BuildContext::new(1, 0)).err().unwrap().to_string();
        assert!(e.contains("stop_radius") && e.contains("stop_distance"), "{e}");
    }

    #[test]
    fn every_contract_is_declared_once() {
        let c = contracts();
        for name in ["clip_image", "depth_encoder", "planner", "fild_planner", "mvtopo_fusion", "landmark_scorer", "waypoint_predictor"] {
            assert!(contract(name).is_some(), "{name}");
        }
        let mut names: Vec<&str> = c.iter().map(|c| c.name).collect();
        names.sort();
        let before = names.len();
        names.dedup();
        assert_eq!(before, names.len());
    }
}
