//! Typed reads of an agent's `[agent]` options. The registry has already refused keys the
//! agent does not declare, so these only check values; every error names the option.

use super::AgentError;

pub fn opt_err(key: &str, reason: impl Into<String>) -> AgentError {
    AgentError::Option { key: key.into(), reason: reason.into() }
}

/// An agent's options table.
#[derive(Clone, Copy)]
pub struct Options<'a> {
    pub table: &'a toml::Table,
}

impl<'a> Options<'a> {
    pub fn new(table: &'a toml::Table) -> Self {
        Options { table }
    }

    pub fn str(&self, key: &str, default: &'a str) -> Result<&'a str, AgentError> {
        match self.table.get(key) {
            None => Ok(default),
            Some(toml::Value::String(s)) => Ok(s),
            Some(v) => Err(opt_err(key, format!("expected a string, got {v}"))),
        }
    }

    /// One of `allowed` (their list is the error).
    pub fn choice(&self, key: &str, allowed: &[&'a str], default: &'a str) -> Result<&'a str, AgentError> {
        let v = self.str(key, default)?;
        if allowed.contains(&v) {
            Ok(v)
        } else {
            Err(opt_err(key, format!("`{v}`: expected {}", allowed.iter().map(|a| format!("\"{a}\"")).collect::<Vec<_>>().join(" or "))))
        }
    }

    pub fn f64(&self, key: &str, default: f64) -> Result<f64, AgentError> {
        match self.table.get(key) {
            None => Ok(default),
            Some(toml::Value::Float(f)) => Ok(*f),
            Some(toml::Value::Integer(i)) => Ok(*i as f64),
            Some(v) => Err(opt_err(key, format!("expected a number, got {v}"))),
        }
    }

    pub fn bool(&self, key: &str, default: bool) -> Result<bool, AgentError> {
        match self.table.get(key) {
            None => Ok(default),
            Some(toml::Value::Boolean(b)) => Ok(*b),
            Some(v) => Err(opt_err(key, format!("expected true or false, got {v}"))),
        }
    }

    /// true, false, or "auto"/absent (None: the agent decides from the profile).
    pub fn auto_bool(&self, key: &str) -> Result<Option<bool>, AgentError> {
        match self.table.get(key) {
            None => Ok(None),
            Some(toml::Value::Boolean(b)) => Ok(Some(*b)),
            Some(toml::Value::String(s)) if s == "auto" => Ok(None),
            Some(v) => Err(opt_err(key, format!("expected true, false or \"auto\", got {v}"))),
        }
    }

    /// A positive integer, or None when absent.
    pub fn positive(&self, key: &str) -> Result<Option<usize>, AgentError> {
        match self.table.get(key) {
            None => Ok(None),
            Some(toml::Value::Integer(i)) if *i >= 1 => Ok(Some(*i as usize)),
            Some(v) => Err(opt_err(key, format!("expected a positive integer, got {v}"))),
        }
    }

    /// A sub-table (`[agent.landmarks]`), or None when absent.
    pub fn table(&self, key: &str) -> Result<Option<&'a toml::Table>, AgentError> {
        match self.table.get(key) {
            None => Ok(None),
            Some(toml::Value::Table(t)) => Ok(Some(t)),
            Some(_) => Err(opt_err(key, format!("expected a table ([agent.{key}])"))),
        }
    }

    /// The options without `keys` (a variant hands the rest to its backbone).
    pub fn without(&self, keys: &[&str]) -> toml::Table {
        let mut t = self.table.clone();
        for k in keys {
            t.remove(*k);
        }
        t
    }
}
