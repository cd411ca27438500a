//! Fusion ART, EM-ART and SM-ART as SMART defines them (seed file
//! `/work/shared/seeds/003_f509981e82d38af2.txt`; "line N" below is a line of that file).
//!
//! # Fusion ART (Section 3.2.1, lines 71-103)
//! * Inputs: channel k carries `I^k` with every `I_i^k` in [0, 1] (line 75). The activity vector
//!   `x^k` is the complement code `[I^k, 1 - I^k]` (the paper names fusion ART [13] but does not
//!   write complement coding out; it is the coding of fusion ART in [13], and it keeps
//!   `|x^k| = n_k` constant, so the vigilance denominator never vanishes).
//! * Choice, Eq. 1 (line 85): `T_j = sum_k gamma^k |x^k ∧ w_j^k| / (alpha^k + |w_j^k|)`, with
//!   `(p ∧ q)_i = min(p_i, q_i)` and `|p| = sum_i p_i` (line 88), over all committed categories.
//! * Competition (line 90): the highest `T_j` wins; ties go to the lowest index (our choice).
//! * Template matching, Eq. 2 (line 93): `m_J^k = |x^k ∧ w_J^k| / |x^k| >= rho^k` for every k;
//!   on a failure J is reset and the next best is tried, and when none resonates an uncommitted
//!   node is recruited (line 96).
//! * Learning, Eq. 3 (line 100): `w_J^k <- (1 - beta^k) w_J^k + beta^k (x^k ∧ w_J^k)`.
//! * Parameter ranges (line 79): `alpha^k >= 0`, `beta^k, gamma^k, rho^k` in [0, 1].
//!
//! # Defaults ([`ChannelParams::PAPER`])
//! * `rho = 0.98`: the vigilance, "we set rho = 0.98 as the default value" (line 286).
//! * `gamma = 1e-4`: the paper names it the *contribution* parameter gamma, not the choice
//!   parameter alpha: "the contribution parameters gamma = 0.0001, and learning rate parameters
//!   beta = 0.4" (line 276). With one gamma for every channel it scales every `T_j` alike and
//!   so never changes the winner.
//! * `beta = 0.4`: the learning rate (line 276).
//! * `alpha = 0.1`: the paper gives no value for the choice parameter; 0.1 is our choice (a
//!   common fusion ART value); against `|w_j^k|`, which is about `n_k` for a complement-coded
//!   CLIP template, it hardly matters.
//!
//! # Where `faer` is used, and where it is not
//! Templates of a channel are one dense row-major matrix `W^k` (categories × 2 n_k). The norms
//! `|w_j^k|` of all categories are one matrix-vector product `W^k · 1`, done by faer's
//! `matmul`. The fuzzy AND `|x^k ∧ w_j^k|` is a sum of element-wise minima, which is not a
//! product of matrices, so it is an element-wise loop over the rows of `W^k`; the division and
//! the weighted sum over channels are element-wise too.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

/// What fusion ART, EM-ART and SM-ART refuse, instead of panicking.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ArtError {
    #[error("fusion ART needs at least one input channel")]
    NoChannels,
    #[error("{what}: expected {expected}, got {got}")]
    Count { what: &'static str, expected: usize, got: usize },
    #[error("channel {channel} has dimension 0")]
    EmptyChannel { channel: usize },
    #[error("channel {channel}: expected {expected} values, got {got}")]
    Dimension { channel: usize, expected: usize, got: usize },
    #[error("channel {channel}, component {index}: {value} is not finite")]
    NotFinite { channel: usize, index: usize, value: f64 },
    #[error("channel {channel}, component {index}: {value} is outside [0, 1]")]
    OutOfRange { channel: usize, index: usize, value: f64 },
    #[error("parameter `{name}` = {value} (channel {channel}): {reason}")]
    Parameter { name: &'static str, channel: usize, value: f64, reason: &'static str },
    #[error("{0}")]
    Invalid(&'static str),
    #[error("observation {step}: {reason}")]
    Observation { step: usize, reason: String },
}

/// Fusion ART parameters of one channel (line 79).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChannelParams {
    /// Choice parameter `alpha^k >= 0` (Eq. 1).
    pub alpha: f64,
    /// Learning rate `beta^k` in [0, 1] (Eq. 3).
    pub beta: f64,
    /// Contribution parameter `gamma^k` in [0, 1] (Eq. 1).
    pub gamma: f64,
    /// Vigilance `rho^k` in [0, 1] (Eq. 2).
    pub rho: f64,
}

impl ChannelParams {
    /// The paper's values: rho = 0.98 (line 286), gamma = 1e-4 and beta = 0.4 (line 276);
    /// alpha = 0.1 is ours (the paper gives none).
    pub const PAPER: ChannelParams = ChannelParams { alpha: 0.1, beta: 0.4, gamma: 1e-4, rho: 0.98 };

    /// The ranges of line 79; every value finite.
    pub fn validate(&self, channel: usize) -> Result<(), ArtError> {
        let bad = |name, value: f64, reason| Err(ArtError::Parameter { name, channel, value, reason });
        if !self.alpha.is_finite() || self.alpha < 0.0 {
            return bad("alpha", self.alpha, "must be finite and >= 0");
        }
        for (name, value) in [("beta", self.beta), ("gamma", self.gamma), ("rho", self.rho)] {
            if !(0.0..=1.0).contains(&value) {
                return bad(name, value, "must lie in [0, 1]");
            }
        }
        Ok(())
    }
}

/// Checks that every value is finite and in [0, 1] (line 75).
fn check_unit(channel: usize, values: &[f64]) -> Result<(), ArtError> {
    for (index, &value) in values.iter().enumerate() {
        if !value.is_finite() {
            return Err(ArtError::NotFinite { channel, index, value });
        }
        if !(0.0..=1.0).contains(&value) {
            return Err(ArtError::OutOfRange { channel, index, value });
        }
    }
    Ok(())
}

/// Complement coding `[x, 1 - x]` of an input in [0, 1]; refuses NaN and values outside.
pub fn complement_code(input: &[f64]) -> Result<Vec<f64>, ArtError> {
    check_unit(0, input)?;
    Ok(input.iter().copied().chain(input.iter().map(|v| 1.0 - v)).collect())
}

/// `|p ∧ q| = sum_i min(p_i, q_i)` (line 88).
fn fuzzy_and_norm(p: &[f64], q: &[f64]) -> f64 {
    p.iter().zip(q).map(|(a, b)| a.min(*b)).sum()
}

/// The outcome of presenting one input to [`FusionArt::learn`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Resonance {
    /// The category that resonated (or was recruited) and learned.
    pub category: usize,
    /// Whether it is a newly recruited node.
    pub recruited: bool,
    /// How many committed categories were tried and reset before it.
    pub resets: usize,
}

/// A multi-channel fusion ART network (Eq. 1-3) with complement-coded channels.
#[derive(Debug, Clone)]
pub struct FusionArt {
    dims: Vec<usize>,
    params: Vec<ChannelParams>,
    /// Per channel: row-major templates, one row of `2 * dims[k]` per committed category.
    weights: Vec<Vec<f64>>,
    categories: usize,
}

impl FusionArt {
    /// A network with no committed category; `dims[k]` is the raw (uncoded) width of channel k.
    pub fn new(dims: &[usize], params: &[ChannelParams]) -> Result<Self, ArtError> {
        if dims.is_empty() {
            return Err(ArtError::NoChannels);
        }
        if params.len() != dims.len() {
            return Err(ArtError::Count { what: "channel parameters", expected: dims.len(), got: params.len() });
        }
        for (channel, (&d, p)) in dims.iter().zip(params).enumerate() {
            if d == 0 {
                return Err(ArtError::EmptyChannel { channel });
            }
            p.validate(channel)?;
        }
        Ok(FusionArt { dims: dims.to_vec(), params: params.to_vec(), weights: vec![Vec::new(); dims.len()], categories: 0 })
    }

    pub fn n_categories(&self) -> usize {
        self.categories
    }

    pub fn n_channels(&self) -> usize {
        self.dims.len()
    }

    pub fn params(&self) -> &[ChannelParams] {
        &self.params
    }

    /// The complement-coded template `w_j^k`, or `None` past the committed categories.
    pub fn template(&self, category: usize, channel: usize) -> Option<&[f64]> {
        let width = 2 * *self.dims.get(channel)?;
        (category < self.categories).then(|| &self.weights[channel][category * width..(category + 1) * width])
    }

    /// Validates a raw input (one slice per channel, values in [0, 1]) and complement-codes it.
    pub fn code(&self, input: &[&[f64]]) -> Result<Vec<Vec<f64>>, ArtError> {
        if input.len() != self.dims.len() {
            return Err(ArtError::Count { what: "input channels", expected: self.dims.len(), got: input.len() });
        }
        input
            .iter()
            .enumerate()
            .map(|(channel, values)| {
                if values.len() != self.dims[channel] {
                    return Err(ArtError::Dimension { channel, expected: self.dims[channel], got: values.len() });
                }
                check_unit(channel, values)?;
                Ok(values.iter().copied().chain(values.iter().map(|v| 1.0 - v)).collect())
            })
            .collect()
    }

    fn check_coded(&self, x: &[Vec<f64>]) -> Result<(), ArtError> {
        if x.len() != self.dims.len() {
            return Err(ArtError::Count { what: "input channels", expected: self.dims.len(), got: x.len() });
        }
        for (channel, xk) in x.iter().enumerate() {
            if xk.len() != 2 * self.dims[channel] {
                return Err(ArtError::Dimension { channel, expected: 2 * self.dims[channel], got: xk.len() });
            }
            check_unit(channel, xk)?;
        }
        Ok(())
    }

    /// Eq. 1 for every committed category, from a complement-coded input (see [`Self::code`]).
    pub fn choice(&self, x: &[Vec<f64>]) -> Result<Vec<f64>, ArtError> {
        self.check_coded(x)?;
        let p = self.categories;
        let mut t = vec![0.0; p];
        if p == 0 {
            return Ok(t);
        }
        for (k, xk) in x.iter().enumerate() {
            let width = xk.len();
            let w = &self.weights[k];
            // |w_j^k| for all j at once: W^k · 1 (a dense matrix-vector product, faer).
            let mut norms = Mat::<f64>::zeros(p, 1);
            let ones = Mat::<f64>::from_fn(width, 1, |_, _| 1.0);
            matmul(norms.as_mut(), Accum::Replace, MatRef::from_row_major_slice(w, p, width), ones.as_ref(), 1.0, Par::Seq);
            let ChannelParams { alpha, gamma, .. } = self.params[k];
            for (j, tj) in t.iter_mut().enumerate() {
                // |x^k ∧ w_j^k|: element-wise minima, summed (not a matrix product).
                let and = fuzzy_and_norm(xk, &w[j * width..(j + 1) * width]);
                *tj += gamma * and / (alpha + norms[(j, 0)]);
            }
        }
        Ok(t)
    }

    /// Eq. 2: `m_j^k = |x^k ∧ w_j^k| / |x^k|` (`|x^k| = n_k` for a complement code).
    pub fn match_ratio(&self, x: &[Vec<f64>], category: usize, channel: usize) -> Result<f64, ArtError> {
        self.check_coded(x)?;
        let w = self.template(category, channel).ok_or(ArtError::Invalid("no such category or channel"))?;
        let xk = &x[channel];
        let norm: f64 = xk.iter().sum();
        Ok(if norm > 0.0 { fuzzy_and_norm(xk, w) / norm } else { 1.0 })
    }

    /// Resonance search without learning: the committed categories in decreasing `T_j` (ties:
    /// lowest index first); the first passing Eq. 2 in every channel. Returns it (if any) and
    /// how many were reset before it.
    pub fn search(&self, x: &[Vec<f64>]) -> Result<(Option<usize>, usize), ArtError> {
        let t = self.choice(x)?;
        let mut order: Vec<usize> = (0..t.len()).collect();
        order.sort_by(|&a, &b| t[b].total_cmp(&t[a]).then(a.cmp(&b)));
        for (resets, &j) in order.iter().enumerate() {
            let mut pass = true;
            for k in 0..self.dims.len() {
                if self.match_ratio(x, j, k)? < self.params[k].rho {
                    pass = false;
                    break;
                }
            }
            if pass {
                return Ok((Some(j), resets));
            }
        }
        Ok((None, order.len()))
    }

    /// Presents a raw input: search, then Eq. 3 on the resonating category, or recruit an
    /// uncommitted node. Our choice where the paper is silent (line 96): a recruited node
    /// takes the input as its template (fast commit, `w = x`, i.e. beta = 1 for the first
    /// presentation), as in fuzzy/fusion ART.
    pub fn learn(&mut self, input: &[&[f64]]) -> Result<Resonance, ArtError> {
        let x = self.code(input)?;
        self.learn_coded(&x)
    }

    /// [`Self::learn`] from an already complement-coded input.
    pub fn learn_coded(&mut self, x: &[Vec<f64>]) -> Result<Resonance, ArtError> {
        let (found, resets) = self.search(x)?;
        match found {
            Some(j) => {
                for (k, xk) in x.iter().enumerate() {
                    let width = xk.len();
                    let beta = self.params[k].beta;
                    for (w, &xi) in self.weights[k][j * width..(j + 1) * width].iter_mut().zip(xk) {
                        *w = (1.0 - beta) * *w + beta * xi.min(*w);
                    }
                }
                Ok(Resonance { category: j, recruited: false, resets })
            }
            None => {
                for (k, xk) in x.iter().enumerate() {
                    self.weights[k].extend_from_slice(xk);
                }
                self.categories += 1;
                Ok(Resonance { category: self.categories - 1, recruited: true, resets })
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// EM-ART (Section 3.2.2, Algorithm 1 at lines 127-143)
// ---------------------------------------------------------------------------------------------

/// Normalises a CLIP embedding into [0, 1] (Algorithm 1 step 4, "Normalize the input vectors",
/// line 133; the paper does not say how): L2-normalise, then map each component `c` in [-1, 1]
/// to `(1 + c) / 2`. Refuses an empty, non-finite or all-zero embedding.
pub fn normalise_embedding(embedding: &[f32]) -> Result<Vec<f64>, ArtError> {
    if embedding.is_empty() {
        return Err(ArtError::EmptyChannel { channel: 0 });
    }
    if let Some((index, &v)) = embedding.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(ArtError::NotFinite { channel: 0, index, value: v as f64 });
    }
    let norm = embedding.iter().map(|&v| (v as f64) * (v as f64)).sum::<f64>().sqrt();
    if norm <= 0.0 || !norm.is_finite() {
        return Err(ArtError::Invalid("an embedding with zero (or overflowing) norm cannot be normalised"));
    }
    Ok(embedding.iter().map(|&v| ((1.0 + v as f64 / norm) / 2.0).clamp(0.0, 1.0)).collect())
}

/// How EM-ART maps a CLIP embedding into fusion ART's [0, 1] inputs (Algorithm 1 step 4,
/// "Normalize the input vectors"; the paper does not say how).
#[derive(Debug, Clone, PartialEq)]
pub enum Normaliser {
    /// [`normalise_embedding`]: `(1 + c) / 2` of the L2-normalised embedding. Every component
    /// lands near 0.5 (a 512-d unit vector has components of about 0.04), so the template
    /// match of Eq. 2 stays above 0.98 for views whose cosine is as low as about 0.4.
    Unit,
    /// Per dimension, min-max over a set of embeddings (the scene's exploration), as fuzzy ART
    /// inputs are usually scaled: each dimension's observed range becomes [0, 1], so the
    /// vigilance compares observations on the scale they differ by. Values are clamped.
    MinMax { min: Vec<f64>, max: Vec<f64> },
}

impl Normaliser {
    /// Min-max over `rows` (each of width `dim`, L2-normalised first as CLIP embeddings are
    /// compared); a dimension that never varies maps to 0.5.
    pub fn min_max<'a>(rows: impl IntoIterator<Item = &'a [f32]>, dim: usize) -> Result<Self, ArtError> {
        let mut min = vec![f64::INFINITY; dim];
        let mut max = vec![f64::NEG_INFINITY; dim];
        let mut any = false;
        for r in rows {
            let u = unit_embedding(r, dim)?;
            for (i, v) in u.iter().enumerate() {
                min[i] = min[i].min(*v);
                max[i] = max[i].max(*v);
            }
            any = true;
        }
        if !any {
            return Err(ArtError::Invalid("min-max normalisation needs at least one embedding"));
        }
        Ok(Normaliser::MinMax { min, max })
    }

    pub fn apply(&self, embedding: &[f32]) -> Result<Vec<f64>, ArtError> {
        match self {
            Normaliser::Unit => normalise_embedding(embedding),
            Normaliser::MinMax { min, max } => {
                let u = unit_embedding(embedding, min.len())?;
                Ok(u.iter().zip(min.iter().zip(max)).map(|(v, (lo, hi))| if hi > lo { ((v - lo) / (hi - lo)).clamp(0.0, 1.0) } else { 0.5 }).collect())
            }
        }
    }
}

/// The L2-normalised embedding as f64; refuses a wrong width, non-finite values and zero.
fn unit_embedding(embedding: &[f32], dim: usize) -> Result<Vec<f64>, ArtError> {
    if embedding.len() != dim {
        return Err(ArtError::Dimension { channel: 0, expected: dim, got: embedding.len() });
    }
    if let Some((index, &v)) = embedding.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(ArtError::NotFinite { channel: 0, index, value: v as f64 });
    }
    let norm = embedding.iter().map(|&v| (v as f64) * (v as f64)).sum::<f64>().sqrt();
    if norm <= 0.0 || !norm.is_finite() {
        return Err(ArtError::Invalid("an embedding with zero (or overflowing) norm cannot be normalised"));
    }
    Ok(embedding.iter().map(|&v| v as f64 / norm).collect())
}

/// Normalises the agent orientation `d` of `I_partial` (line 249) into [0, 1], our choice:
/// `[(1 + cos θ) / 2, (1 + sin θ) / 2]`, which has no seam at θ = 2π (θ in radians).
pub fn normalise_heading(heading: f64) -> Result<[f64; 2], ArtError> {
    if !heading.is_finite() {
        return Err(ArtError::NotFinite { channel: 1, index: 0, value: heading });
    }
    Ok([((1.0 + heading.cos()) / 2.0).clamp(0.0, 1.0), ((1.0 + heading.sin()) / 2.0).clamp(0.0, 1.0)])
}

/// The two EM-ART input patterns of Section 5.1.1 (line 249).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputPattern {
    /// `I_pano = [O_pano]`: one channel, the panoramic embedding (the paper's final choice,
    /// line 268).
    Pano,
    /// `I_partial = [O_partial, d]`: the 90° view embedding and the orientation; we make them
    /// two fusion ART channels (visual, heading), each with its own vigilance.
    Partial,
}

/// One step of an exploration trajectory.
#[derive(Debug, Clone, Copy)]
pub struct Observation<'a> {
    /// The CLIP image embedding (panoramic for `Pano`, the 90° view for `Partial`).
    pub embedding: &'a [f32],
    /// Agent heading in radians (used by `Partial` only).
    pub heading: f64,
    /// Agent position (metres); not an ART input, kept to place the event nodes.
    pub position: [f64; 3],
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmArtConfig {
    pub pattern: InputPattern,
    /// F1-F2 parameters of the visual channel.
    pub visual: ChannelParams,
    /// F1-F2 parameters of the heading channel (`Partial` only; our choice: the same values).
    pub heading: ChannelParams,
    /// Gradient-encoding decay `tau` in (0, 1) of the F2 activations (lines 119, 125: values
    /// "decay over time"; the paper gives no value, 0.1 is ours): when the event differs from
    /// the last one, every activation is multiplied by `1 - tau` and the new event set to 1.
    pub decay: f64,
}

impl Default for EmArtConfig {
    fn default() -> Self {
        EmArtConfig { pattern: InputPattern::Pano, visual: ChannelParams::PAPER, heading: ChannelParams::PAPER, decay: 0.1 }
    }
}

/// EM-ART: the F1-F2 event network (a fusion ART) and the F3 episode layer.
///
/// F3 (Algorithm 1 lines 12-13): each trajectory's graded F2 activation vector `y` becomes the
/// template of one episode node. Our choice where the paper is silent: every trajectory gets its
/// own episode node (no F3 resonance merges two trajectories), so SM-ART replays all of them.
#[derive(Debug, Clone)]
pub struct EmArt {
    config: EmArtConfig,
    dim: usize,
    normaliser: Normaliser,
    events: FusionArt,
    episodes: Vec<Vec<f64>>,
    embedding_sums: Vec<Vec<f64>>,
    positions: Vec<Vec<[f64; 3]>>,
}

impl EmArt {
    /// An empty episodic memory for embeddings of width `dim`.
    pub fn new(dim: usize, config: EmArtConfig) -> Result<Self, ArtError> {
        if !(config.decay > 0.0 && config.decay < 1.0) {
            return Err(ArtError::Parameter { name: "decay", channel: 0, value: config.decay, reason: "must lie in (0, 1)" });
        }
        let events = match config.pattern {
            InputPattern::Pano => FusionArt::new(&[dim], &[config.visual])?,
            InputPattern::Partial => FusionArt::new(&[dim, 2], &[config.visual, config.heading])?,
        };
        Ok(EmArt { config, dim, normaliser: Normaliser::Unit, events, episodes: Vec::new(), embedding_sums: Vec::new(), positions: Vec::new() })
    }

    pub fn config(&self) -> &EmArtConfig {
        &self.config
    }

    /// Use `n` for the embeddings of every trajectory encoded from now on.
    pub fn with_normaliser(mut self, n: Normaliser) -> Self {
        self.normaliser = n;
        self
    }

    /// The F1-F2 event network.
    pub fn events(&self) -> &FusionArt {
        &self.events
    }

    /// `eta`, the number of learned events (line 149).
    pub fn n_events(&self) -> usize {
        self.events.n_categories()
    }

    pub fn n_episodes(&self) -> usize {
        self.episodes.len()
    }

    /// The F3 template of an episode: the graded activation over the events, padded with 0 for
    /// events learned after it.
    pub fn episode_activation(&self, episode: usize) -> Option<Vec<f64>> {
        let mut y = self.episodes.get(episode)?.clone();
        y.resize(self.n_events(), 0.0);
        Some(y)
    }

    /// Decodes an episode's gradient (Algorithm 2 step 3): its events from oldest to newest,
    /// i.e. by increasing activation (ties, only after underflow: lowest index). A revisited event
    /// keeps only its last place in the order, as gradient encoding does.
    pub fn event_sequence(&self, episode: usize) -> Option<Vec<usize>> {
        let y = self.episodes.get(episode)?;
        let mut seq: Vec<usize> = (0..y.len()).filter(|&j| y[j] > 0.0).collect();
        seq.sort_by(|&a, &b| y[a].total_cmp(&y[b]).then(a.cmp(&b)));
        Some(seq)
    }

    /// Algorithm 1 for one trajectory: every observation goes through code activation,
    /// competition, template matching and learning (or recruiting); then the graded activation
    /// vector is stored as an episode node. The whole trajectory is checked before anything is
    /// learned, so a bad observation leaves the memory unchanged. Returns the episode index.
    pub fn encode_trajectory(&mut self, trajectory: &[Observation]) -> Result<usize, ArtError> {
        if trajectory.is_empty() {
            return Err(ArtError::Invalid("an exploration trajectory needs at least one observation"));
        }
        let mut coded = Vec::with_capacity(trajectory.len());
        let mut units = Vec::with_capacity(trajectory.len());
        for (step, o) in trajectory.iter().enumerate() {
            let fail = |e: ArtError| ArtError::Observation { step, reason: e.to_string() };
            if o.embedding.len() != self.dim {
                return Err(fail(ArtError::Dimension { channel: 0, expected: self.dim, got: o.embedding.len() }));
            }
            if o.position.iter().any(|v| !v.is_finite()) {
                return Err(ArtError::Observation { step, reason: "position is not finite".into() });
            }
            let visual = self.normaliser.apply(o.embedding).map_err(fail)?;
            let x = match self.config.pattern {
                InputPattern::Pano => self.events.code(&[&visual]),
                InputPattern::Partial => {
                    let h = normalise_heading(o.heading).map_err(fail)?;
                    self.events.code(&[&visual, &h])
                }
            }
            .map_err(fail)?;
            units.push(unit_embedding(o.embedding, self.dim).map_err(fail)?);
            coded.push(x);
        }
        let mut y: Vec<f64> = Vec::new();
        let mut last = None;
        for ((x, unit), o) in coded.iter().zip(&units).zip(trajectory) {
            let r = self.events.learn_coded(x)?;
            if r.recruited {
                self.embedding_sums.push(vec![0.0; self.dim]);
                self.positions.push(Vec::new());
            }
            for (s, u) in self.embedding_sums[r.category].iter_mut().zip(unit) {
                *s += u;
            }
            self.positions[r.category].push(o.position);
            if last != Some(r.category) {
                y.iter_mut().for_each(|v| *v *= 1.0 - self.config.decay);
                if y.len() <= r.category {
                    y.resize(r.category + 1, 0.0);
                }
                y[r.category] = 1.0;
                last = Some(r.category);
            }
        }
        self.episodes.push(y);
        Ok(self.episodes.len() - 1)
    }

    /// An event node's visual embedding, our choice: the mean of the L2-normalised CLIP
    /// embeddings of the observations it learned, L2-normalised again (ready for CLIP cosine
    /// matching).
    pub fn event_embedding(&self, event: usize) -> Option<Vec<f32>> {
        let s = self.embedding_sums.get(event)?;
        let norm = s.iter().map(|v| v * v).sum::<f64>().sqrt();
        Some(s.iter().map(|v| if norm > 0.0 { (v / norm) as f32 } else { 0.0 }).collect())
    }

    /// An event node's position, our choice: the medoid, i.e. the observed position nearest the
    /// mean of its observations' positions (always a visited, hence navigable, point; ties: the
    /// earliest).
    pub fn event_position(&self, event: usize) -> Option<[f64; 3]> {
        let ps = self.positions.get(event)?;
        let n = ps.len() as f64;
        let mean = ps.iter().fold([0.0; 3], |m, p| [m[0] + p[0] / n, m[1] + p[1] / n, m[2] + p[2] / n]);
        let mut best: Option<([f64; 3], f64)> = None;
        for p in ps {
            let d = distance(p, &mean);
            if best.is_none_or(|(_, b)| d < b) {
                best = Some((*p, d));
            }
        }
        best.map(|(p, _)| p)
    }
}

fn distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

// ---------------------------------------------------------------------------------------------
// SM-ART (Section 3.2.3, Eq. 4 at line 151, Algorithm 2 at lines 168-179)
// ---------------------------------------------------------------------------------------------

/// SM-ART parameters. Channels (line 156): `I^1` one-hot source, `I^2` one-cold target,
/// `I^3` ones with `h_ij` at the target; each of width `eta`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmArtConfig {
    /// Choice parameter of all three channels (the paper gives none; ours, as for EM-ART).
    pub alpha: f64,
    /// Contribution parameter of all three channels (line 276's 1e-4).
    pub gamma: f64,
    /// Learning rate of all three channels. Our choice: 1 (fast learning), so the template
    /// becomes the fuzzy AND of the one-cold inputs (line 156: "the fuzzy AND operation retains
    /// the smaller values") and reads back exactly `h_ij`; line 276's 0.4 is for EM-ART.
    pub beta: f64,
    /// `h_ij = d / (d + scale)` maps the distance `d` (metres, between the two nodes'
    /// positions) into [0, 1) (line 154 says only "normalized distance" in (0, 1)); ours.
    pub distance_scale: f64,
}

impl Default for SmArtConfig {
    fn default() -> Self {
        SmArtConfig { alpha: ChannelParams::PAPER.alpha, gamma: ChannelParams::PAPER.gamma, beta: 1.0, distance_scale: 1.0 }
    }
}

/// A node of the spatial memory graph: one EM-ART event.
#[derive(Debug, Clone, PartialEq)]
pub struct SpatialNode {
    pub event: usize,
    pub embedding: Vec<f32>,
    pub position: [f64; 3],
}

/// A directed edge `e_ij = (n_i, n_j, h_ij)` of Eq. 4 (line 151), read out of SM-ART.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpatialEdge {
    pub from: usize,
    pub to: usize,
    /// `h_ij` as SM-ART's channel-3 template holds it.
    pub weight: f64,
    /// Straight-line distance between the two nodes' positions, metres.
    pub length: f64,
}

/// The consolidated spatial memory: a directed graph (line 166) and the SM-ART network.
#[derive(Debug, Clone)]
pub struct SpatialMemory {
    pub nodes: Vec<SpatialNode>,
    /// Sorted by (from, to).
    pub edges: Vec<SpatialEdge>,
    /// SM-ART itself: one F2 category per source node (a semantic fragment `S_i`, line 149).
    pub art: FusionArt,
}

/// Algorithm 2: replays every episode of `em` (read out its F3 template, decode the event order),
/// presents each consecutive pair `(n_i, n_j)` to SM-ART, and reads the graph out of the learned
/// categories. Source channel vigilance 1 (our choice) gives one category per source node, so all
/// edges leaving a node, from every episode, merge there; target and weight channels have
/// vigilance 0. A target `j` of category `c` is an edge when `w_c^2[j] < 1`.
pub fn consolidate(em: &EmArt, config: &SmArtConfig) -> Result<SpatialMemory, ArtError> {
    let eta = em.n_events();
    if eta == 0 {
        return Err(ArtError::Invalid("EM-ART has learned no event to consolidate"));
    }
    if !(config.distance_scale.is_finite() && config.distance_scale > 0.0) {
        return Err(ArtError::Parameter { name: "distance_scale", channel: 2, value: config.distance_scale, reason: "must be finite and > 0" });
    }
    let p = |rho| ChannelParams { alpha: config.alpha, beta: config.beta, gamma: config.gamma, rho };
    let mut art = FusionArt::new(&[eta, eta, eta], &[p(1.0), p(0.0), p(0.0)])?;
    let nodes: Vec<SpatialNode> = (0..eta)
        .map(|j| SpatialNode {
            event: j,
            embedding: em.event_embedding(j).unwrap_or_default(),
            position: em.event_position(j).unwrap_or([0.0; 3]),
        })
        .collect();
    for episode in 0..em.n_episodes() {
        let seq = em.event_sequence(episode).unwrap_or_default();
        for pair in seq.windows(2) {
            let (i, j) = (pair[0], pair[1]);
            let d = distance(&nodes[i].position, &nodes[j].position);
            let h = d / (d + config.distance_scale);
            let mut source = vec![0.0; eta];
            source[i] = 1.0;
            let mut target = vec![1.0; eta];
            target[j] = 0.0;
            let mut weight = vec![1.0; eta];
            weight[j] = h;
            art.learn(&[&source, &target, &weight])?;
        }
    }
    let mut edges = Vec::new();
    for c in 0..art.n_categories() {
        let (w1, w2, w3) = (art.template(c, 0), art.template(c, 1), art.template(c, 2));
        let (Some(w1), Some(w2), Some(w3)) = (w1, w2, w3) else { continue };
        let Some(from) = (0..eta).find(|&i| w1[i] >= 1.0) else { continue };
        for to in (0..eta).filter(|&j| w2[j] < 1.0) {
            edges.push(SpatialEdge { from, to, weight: w3[to], length: distance(&nodes[from].position, &nodes[to].position) });
        }
    }
    edges.sort_by_key(|e| (e.from, e.to));
    Ok(SpatialMemory { nodes, edges, art })
}

#[cfg(test)]
mod tests {
    use super::*;

    const EPS: f64 = 1e-12;

    fn params(alpha: f64, gamma: f64, beta: f64, rho: f64) -> ChannelParams {
        ChannelParams { alpha, beta, gamma, rho }
    }

    /// A one-channel (width 2) network holding the given complement-coded templates.
    fn net(rho: f64, templates: &[[f64; 4]]) -> FusionArt {
        let mut art = FusionArt::new(&[2], &[params(0.1, 1.0, 0.4, rho)]).unwrap();
        for t in templates {
            art.weights[0].extend_from_slice(t);
            art.categories += 1;
        }
        art
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < EPS
    }

    #[test]
    fn paper_defaults_are_the_papers_symbols() {
        let p = ChannelParams::PAPER;
        assert_eq!((p.rho, p.gamma, p.beta, p.alpha), (0.98, 1e-4, 0.4, 0.1));
        assert!(p.validate(0).is_ok());
    }

    #[test]
    fn complement_coding_keeps_the_norm_constant() {
        assert_eq!(complement_code(&[0.25, 0.75, 0.0]).unwrap(), vec![0.25, 0.75, 0.0, 0.75, 0.25, 1.0]);
        for x in [[0.0, 0.0, 0.0], [1.0, 0.5, 0.125], [0.3, 0.9, 0.6]] {
            let s: f64 = complement_code(&x).unwrap().iter().sum();
            assert!(close(s, 3.0));
        }
        assert!(matches!(complement_code(&[0.5, f64::NAN]), Err(ArtError::NotFinite { index: 1, .. })));
        assert!(matches!(complement_code(&[1.5]), Err(ArtError::OutOfRange { index: 0, .. })));
        assert!(matches!(complement_code(&[-0.1]), Err(ArtError::OutOfRange { .. })));
    }

    #[test]
    fn choice_function_for_two_categories_by_hand() {
        // x = [0.75, 0.25, 0.25, 0.75]; alpha = 0.1, gamma = 0.5.
        let mut art = FusionArt::new(&[2], &[params(0.1, 0.5, 0.4, 0.5)]).unwrap();
        assert!(art.learn(&[&[1.0, 0.0]]).unwrap().recruited); // w0 = [1, 0, 0, 1]
        assert!(art.learn(&[&[0.0, 1.0]]).unwrap().recruited); // w1 = [0, 1, 1, 0] (match 0 < 0.5)
        let x = art.code(&[&[0.75, 0.25]]).unwrap();
        let t = art.choice(&x).unwrap();
        // |x ∧ w0| = 0.75 + 0 + 0 + 0.75 = 1.5, |w0| = 2: T0 = 0.5 * 1.5 / 2.1.
        // |x ∧ w1| = 0 + 0.25 + 0.25 + 0 = 0.5, |w1| = 2: T1 = 0.5 * 0.5 / 2.1.
        assert!(close(t[0], 0.75 / 2.1), "{t:?}");
        assert!(close(t[1], 0.25 / 2.1), "{t:?}");
        assert!(close(art.match_ratio(&x, 0, 0).unwrap(), 0.75));
        assert!(close(art.match_ratio(&x, 1, 0).unwrap(), 0.25));
    }

    #[test]
    fn choice_sums_channels_weighted_by_gamma() {
        let mut art = FusionArt::new(&[1, 1], &[params(0.0, 0.25, 1.0, 0.0), params(0.0, 0.75, 1.0, 0.0)]).unwrap();
        art.learn(&[&[1.0], &[0.0]]).unwrap(); // w = ([1, 0], [0, 1])
        let x = art.code(&[&[0.5], &[0.5]]).unwrap();
        // channel 1: |[0.5,0.5] ∧ [1,0]| / |[1,0]| = 0.5; channel 2 likewise 0.5.
        assert!(close(art.choice(&x).unwrap()[0], 0.25 * 0.5 + 0.75 * 0.5));
    }

    #[test]
    fn vigilance_passes_at_the_boundary_and_fails_just_above() {
        let x = complement_code(&[0.75, 0.25]).unwrap();
        // match with [1, 0, 0, 1] is exactly 0.75 (binary-exact numbers).
        assert_eq!(net(0.75, &[[1.0, 0.0, 0.0, 1.0]]).search(std::slice::from_ref(&x)).unwrap(), (Some(0), 0));
        let above = 0.75 + f64::EPSILON;
        assert_eq!(net(above, &[[1.0, 0.0, 0.0, 1.0]]).search(&[x]).unwrap(), (None, 1));
    }

    #[test]
    fn resonance_picks_the_highest_choice_that_passes() {
        let x = vec![complement_code(&[0.75, 0.25]).unwrap()];
        // T0 = 1.5 / 2.1 (match 0.75), T1 = 1.0 / 1.1 (match 0.5), T2 = 1.5 / 1.6 (match 0.75).
        let three = net(0.7, &[[1.0, 0.0, 0.0, 1.0], [0.25; 4], [0.5, 0.25, 0.25, 0.5]]);
        let t = three.choice(&x).unwrap();
        assert!(close(t[0], 1.5 / 2.1) && close(t[1], 1.0 / 1.1) && close(t[2], 1.5 / 1.6));
        assert_eq!(three.search(&x).unwrap(), (Some(2), 0));
        // Without category 2 the best (1) fails vigilance 0.7 and is reset; 0 passes.
        let two = net(0.7, &[[1.0, 0.0, 0.0, 1.0], [0.25; 4]]);
        assert_eq!(two.search(&x).unwrap(), (Some(0), 1));
    }

    #[test]
    fn learning_updates_the_template_by_beta() {
        let mut art = net(0.7, &[[1.0, 0.0, 0.0, 1.0]]);
        let r = art.learn(&[&[0.75, 0.25]]).unwrap();
        assert_eq!(r, Resonance { category: 0, recruited: false, resets: 0 });
        // w = 0.6 [1, 0, 0, 1] + 0.4 ([0.75, 0.25, 0.25, 0.75] ∧ [1, 0, 0, 1]) = [0.9, 0, 0, 0.9].
        let w = art.template(0, 0).unwrap();
        for (a, b) in w.iter().zip([0.9, 0.0, 0.0, 0.9]) {
            assert!(close(*a, b), "{w:?}");
        }
    }

    #[test]
    fn an_input_unlike_every_category_recruits_a_node_with_its_code() {
        let mut art = net(0.98, &[[1.0, 0.0, 0.0, 1.0]]);
        let r = art.learn(&[&[0.0, 1.0]]).unwrap();
        assert_eq!(r, Resonance { category: 1, recruited: true, resets: 1 });
        assert_eq!(art.template(1, 0).unwrap(), &[0.0, 1.0, 1.0, 0.0]);
        assert_eq!(art.template(0, 0).unwrap(), &[1.0, 0.0, 0.0, 1.0]);
    }

    #[test]
    fn the_same_input_twice_resonates_with_the_same_node() {
        let mut art = FusionArt::new(&[2], &[ChannelParams::PAPER]).unwrap();
        let first = art.learn(&[&[0.3, 0.6]]).unwrap();
        let second = art.learn(&[&[0.3, 0.6]]).unwrap();
        assert!(first.recruited && !second.recruited);
        assert_eq!((first.category, second.category, art.n_categories()), (0, 0, 1));
        let w = art.template(0, 0).unwrap();
        for (a, b) in w.iter().zip([0.3, 0.6, 0.7, 0.4]) {
            assert!(close(*a, b)); // x ∧ x = x, so the template does not move
        }
    }

    #[test]
    fn ties_go_to_the_lowest_index_and_runs_are_deterministic() {
        let x = vec![complement_code(&[0.75, 0.25]).unwrap()];
        let tied = net(0.5, &[[1.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 1.0]]);
        assert_eq!(tied.search(&x).unwrap(), (Some(0), 0));
        let inputs: Vec<[f64; 2]> = (0..40).map(|i| [((i * 7) % 11) as f64 / 10.0, ((i * 3) % 5) as f64 / 4.0]).collect();
        let run = || {
            let mut art = FusionArt::new(&[2], &[params(0.1, 1e-4, 0.4, 0.9)]).unwrap();
            let cats: Vec<usize> = inputs.iter().map(|v| art.learn(&[v]).unwrap().category).collect();
            (cats, art.weights.clone())
        };
        assert_eq!(run(), run());
    }

    #[test]
    fn bad_input_and_parameters_are_errors() {
        let p = ChannelParams::PAPER;
        assert_eq!(FusionArt::new(&[], &[]).unwrap_err(), ArtError::NoChannels);
        assert!(matches!(FusionArt::new(&[2], &[p, p]), Err(ArtError::Count { .. })));
        assert!(matches!(FusionArt::new(&[0], &[p]), Err(ArtError::EmptyChannel { channel: 0 })));
        for (bad, name) in [
            (ChannelParams { rho: 1.5, ..p }, "rho"),
            (ChannelParams { rho: -0.1, ..p }, "rho"),
            (ChannelParams { rho: f64::NAN, ..p }, "rho"),
            (ChannelParams { beta: 2.0, ..p }, "beta"),
            (ChannelParams { gamma: -1.0, ..p }, "gamma"),
            (ChannelParams { alpha: -0.5, ..p }, "alpha"),
            (ChannelParams { alpha: f64::INFINITY, ..p }, "alpha"),
        ] {
            assert!(matches!(FusionArt::new(&[2, 2], &[p, bad]), Err(ArtError::Parameter { name: n, channel: 1, .. }) if n == name));
        }
        let mut art = FusionArt::new(&[2, 1], &[p, p]).unwrap();
        assert!(matches!(art.learn(&[&[0.5, 0.5]]), Err(ArtError::Count { .. })));
        assert!(matches!(art.learn(&[&[0.5], &[0.5]]), Err(ArtError::Dimension { channel: 0, expected: 2, got: 1 })));
        assert!(matches!(art.learn(&[&[0.5, f64::NAN], &[0.5]]), Err(ArtError::NotFinite { channel: 0, index: 1, .. })));
        assert!(matches!(art.learn(&[&[0.5, 0.5], &[1.01]]), Err(ArtError::OutOfRange { channel: 1, .. })));
        assert_eq!(art.n_categories(), 0);
        assert!(art.choice(&[vec![0.5; 3], vec![0.5; 2]]).is_err());
    }

    // ---- EM-ART and SM-ART -------------------------------------------------------------

    /// A unit-ish embedding of place `axis` (8-d), nudged by `nudge` on component 7.
    fn place(axis: usize, nudge: f32) -> Vec<f32> {
        let mut e = vec![0.0; 8];
        e[axis] = 1.0;
        e[7] = nudge;
        e
    }

    fn obs<'a>(e: &'a [f32], x: f64, heading: f64) -> Observation<'a> {
        Observation { embedding: e, heading, position: [x, 0.0, 0.0] }
    }

    /// Place P (axis 0) around x = 0.5 m, place Q (axis 1) around x = 5.5 m.
    /// Trajectory 1: P P P Q Q Q; trajectory 2: Q Q P P.
    fn two_places(pattern: InputPattern) -> EmArt {
        let (p0, p1, p2) = (place(0, 0.0), place(0, 0.01), place(0, 0.02));
        let (q0, q1, q2) = (place(1, 0.0), place(1, 0.01), place(1, 0.02));
        let mut em = EmArt::new(8, EmArtConfig { pattern, ..EmArtConfig::default() }).unwrap();
        let t1 = [obs(&p0, 0.0, 0.0), obs(&p1, 0.5, 0.0), obs(&p2, 1.0, 0.0), obs(&q0, 5.0, 0.0), obs(&q1, 5.5, 0.0), obs(&q2, 6.0, 0.0)];
        let t2 = [obs(&q1, 5.5, 0.0), obs(&q0, 5.5, 0.0), obs(&p1, 0.5, 0.0), obs(&p0, 0.5, 0.0)];
        assert_eq!(em.encode_trajectory(&t1).unwrap(), 0);
        assert_eq!(em.encode_trajectory(&t2).unwrap(), 1);
        em
    }

    #[test]
    fn normalisation_maps_into_the_unit_interval() {
        let n = normalise_embedding(&[3.0, -4.0, 0.0]).unwrap();
        assert!(close(n[0], 0.8) && close(n[1], 0.1) && close(n[2], 0.5), "{n:?}");
        assert!(normalise_embedding(&[0.0, 0.0]).is_err());
        assert!(normalise_embedding(&[]).is_err());
        assert!(matches!(normalise_embedding(&[1.0, f32::NAN]), Err(ArtError::NotFinite { index: 1, .. })));
        let h = normalise_heading(std::f64::consts::FRAC_PI_2).unwrap();
        assert!(close(h[0], 0.5) && close(h[1], 1.0));
        assert!(normalise_heading(f64::INFINITY).is_err());
    }

    #[test]
    fn em_art_two_places_visited_in_turn_give_two_events() {
        let em = two_places(InputPattern::Pano);
        assert_eq!((em.n_events(), em.n_episodes()), (2, 2));
        // Gradient encoding with tau = 0.1: the older event decays to 0.9.
        assert_eq!(em.episode_activation(0).unwrap(), vec![0.9, 1.0]);
        assert_eq!(em.episode_activation(1).unwrap(), vec![1.0, 0.9]);
        assert_eq!(em.event_sequence(0).unwrap(), vec![0, 1]);
        assert_eq!(em.event_sequence(1).unwrap(), vec![1, 0]);
        // Medoids: P saw x = 0, 0.5, 1, 0.5, 0.5 (mean 0.5); Q saw 5, 5.5, 6, 5.5, 5.5.
        assert_eq!(em.event_position(0).unwrap(), [0.5, 0.0, 0.0]);
        assert_eq!(em.event_position(1).unwrap(), [5.5, 0.0, 0.0]);
        let e = em.event_embedding(0).unwrap();
        assert!(e[0] > 0.99 && e[1] == 0.0 && e[7] > 0.0);
    }

    #[test]
    fn min_max_separates_views_that_unit_coding_crowds_together() {
        // Two 512-d embeddings with a cosine of about 0.9: unit coding's components all lie near
        // 0.5, so their match (about 0.99) passes rho = 0.98; min-max over the two spreads
        // every differing dimension over [0, 1] and the second view recruits its own event.
        let a: Vec<f32> = (0..512).map(|i| (i as f32 * 0.7).sin()).collect();
        let b: Vec<f32> = (0..512).map(|i| (i as f32 * 0.7).sin() + 0.45 * (i as f32 * 1.3).cos()).collect();
        let cos = a.iter().zip(&b).map(|(x, y)| x * y).sum::<f32>() / (a.iter().map(|x| x * x).sum::<f32>().sqrt() * b.iter().map(|x| x * x).sum::<f32>().sqrt());
        assert!(cos > 0.85 && cos < 0.95, "{cos}");
        let t = [obs(&a, 0.0, 0.0), obs(&b, 1.0, 0.0)];
        let mut unit = EmArt::new(512, EmArtConfig::default()).unwrap();
        unit.encode_trajectory(&t).unwrap();
        let mm = Normaliser::min_max([&a[..], &b[..]], 512).unwrap();
        let mut spread = EmArt::new(512, EmArtConfig::default()).unwrap().with_normaliser(mm.clone());
        spread.encode_trajectory(&t).unwrap();
        assert_eq!((unit.n_events(), spread.n_events()), (1, 2));
        // Min-max maps the set's extremes to 0 and 1 and clamps what lies outside.
        let x = mm.apply(&a).unwrap();
        assert!(x.iter().all(|v| (0.0..=1.0).contains(v)) && x.contains(&0.0) && x.contains(&1.0));
        assert!(mm.apply(&[1.0; 3]).is_err());
        assert!(Normaliser::min_max(std::iter::empty::<&[f32]>(), 4).is_err());
    }

    #[test]
    fn em_art_partial_separates_headings_that_pano_merges() {
        let p = place(0, 0.0);
        let t = [obs(&p, 0.0, 0.0), obs(&p, 0.0, std::f64::consts::PI)];
        let mut pano = EmArt::new(8, EmArtConfig::default()).unwrap();
        pano.encode_trajectory(&t).unwrap();
        let mut partial = EmArt::new(8, EmArtConfig { pattern: InputPattern::Partial, ..EmArtConfig::default() }).unwrap();
        partial.encode_trajectory(&t).unwrap();
        // Heading match of 0 vs pi: 1 - (|1 - 0| + |0.5 - 0.5|) / 2 = 0.5 < 0.98.
        assert_eq!((pano.n_events(), partial.n_events()), (1, 2));
        assert_eq!(two_places(InputPattern::Partial).n_events(), 2);
    }

    #[test]
    fn em_art_bad_trajectories_are_errors_and_change_nothing() {
        let mut em = two_places(InputPattern::Pano);
        let good = place(2, 0.0);
        let short = vec![1.0f32; 3];
        let zero = vec![0.0f32; 8];
        let nan = place(2, f32::NAN);
        assert!(matches!(em.encode_trajectory(&[]), Err(ArtError::Invalid(_))));
        for bad in [obs(&short, 0.0, 0.0), obs(&zero, 0.0, 0.0), obs(&nan, 0.0, 0.0), obs(&good, f64::NAN, 0.0)] {
            assert!(matches!(em.encode_trajectory(&[obs(&good, 9.0, 0.0), bad]), Err(ArtError::Observation { step: 1, .. })));
        }
        assert_eq!((em.n_events(), em.n_episodes()), (2, 2));
        for decay in [0.0, 1.0, f64::NAN] {
            assert!(matches!(EmArt::new(8, EmArtConfig { decay, ..EmArtConfig::default() }), Err(ArtError::Parameter { name: "decay", .. })));
        }
        let rho = ChannelParams { rho: 1.2, ..ChannelParams::PAPER };
        assert!(EmArt::new(8, EmArtConfig { visual: rho, ..EmArtConfig::default() }).is_err());
        assert!(EmArt::new(0, EmArtConfig::default()).is_err());
    }

    #[test]
    fn sm_art_links_consecutive_places_both_ways_with_normalised_distance() {
        let mem = consolidate(&two_places(InputPattern::Pano), &SmArtConfig::default()).unwrap();
        assert_eq!(mem.nodes.len(), 2);
        assert_eq!(mem.nodes[1].position, [5.5, 0.0, 0.0]);
        // One SM-ART category per source; d = 5 m, h = 5 / (5 + 1).
        assert_eq!(mem.art.n_categories(), 2);
        let pairs: Vec<(usize, usize)> = mem.edges.iter().map(|e| (e.from, e.to)).collect();
        assert_eq!(pairs, vec![(0, 1), (1, 0)]);
        for e in &mem.edges {
            assert!(close(e.weight, 5.0 / 6.0) && close(e.length, 5.0), "{e:?}");
        }
    }

    #[test]
    fn sm_art_merges_repeated_visits_into_one_node_and_one_edge() {
        // A (x = 0) -> B (x = 3), then A -> B -> C (x = 7): A and B are revisited.
        let (a, b, c) = (place(0, 0.0), place(1, 0.0), place(2, 0.0));
        let mut em = EmArt::new(8, EmArtConfig::default()).unwrap();
        em.encode_trajectory(&[obs(&a, 0.0, 0.0), obs(&b, 3.0, 0.0)]).unwrap();
        em.encode_trajectory(&[obs(&a, 0.0, 0.0), obs(&a, 0.0, 0.0), obs(&b, 3.0, 0.0), obs(&c, 7.0, 0.0)]).unwrap();
        assert_eq!(em.n_events(), 3);
        let mem = consolidate(&em, &SmArtConfig::default()).unwrap();
        assert_eq!(mem.nodes.len(), 3);
        // Sources A and B: two categories; A -> B learned twice into the same one.
        assert_eq!(mem.art.n_categories(), 2);
        let got: Vec<(usize, usize, f64)> = mem.edges.iter().map(|e| (e.from, e.to, e.weight)).collect();
        assert_eq!(got.len(), 2);
        assert_eq!((got[0].0, got[0].1, got[1].0, got[1].1), (0, 1, 1, 2));
        assert!(close(got[0].2, 3.0 / 4.0) && close(got[1].2, 4.0 / 5.0));
        // The A category's target template: zero at B, one elsewhere (fuzzy AND of one-cold codes).
        assert_eq!(&mem.art.template(0, 1).unwrap()[..3], &[1.0, 0.0, 1.0]);
    }

    #[test]
    fn sm_art_refuses_an_empty_memory_and_a_bad_scale() {
        let empty = EmArt::new(8, EmArtConfig::default()).unwrap();
        assert!(consolidate(&empty, &SmArtConfig::default()).is_err());
        let em = two_places(InputPattern::Pano);
        for distance_scale in [0.0, -1.0, f64::NAN] {
            assert!(consolidate(&em, &SmArtConfig { distance_scale, ..SmArtConfig::default() }).is_err());
        }
        assert!(consolidate(&em, &SmArtConfig { beta: 1.5, ..SmArtConfig::default() }).is_err());
    }
}
