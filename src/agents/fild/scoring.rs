//! The per-step landmark scoring of one episode (FILD-Nav Sec. 3.3) around `landmarks.rs`:
//! CLIP text features of the instruction and its landmarks (once per episode, cached per
//! phrase for the run), CLIP image features of the 12 views (the feature cache), Eq. 2 on the
//! panorama feature, Eq. 3 per view, E_l (`landmark_scorer` ONNX) for F_S and the scores of
//! Eq. 4, and Eq. 5-6 for P_U and F_U per view.
//!
//! The scorer (models, the per-run cache of phrase features) is shared by all episodes; each
//! episode's tracker and trace live in that episode's `EpisodeState` (`LandmarkEpisode`),
//! opened when the episode starts and dropped with it.

use super::landmarks::{panorama_feature, CorrectedLandmarks, InstructionLandmarks, LandmarkParams, LandmarkTracker};
use crate::agents::etpnav::stages::StepCtx;
use crate::agents::etpnav::{Stage, Timings};
use crate::agents::perception::{model_err, Panorama, ViewEncoder};
use crate::agents::{AgentError, EpisodeState};
use crate::env::ReplayEnv;
use crate::format::episodes::Episode;
use crate::models::{FeatureCache, Model, Tensor, TextTokenizer};
use serde::Serialize;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// CLIP's text feature size (the contracts fix it).
pub const CLIP_DIM: usize = 512;

fn err(e: impl std::fmt::Display) -> AgentError {
    AgentError::Failed(format!("fild-nav: {e}"))
}


/// One planning step of the landmark scoring, for the trace.
#[derive(Debug, Clone, Serialize)]
pub struct LandmarkStepTrace {
    pub step: usize,
    /// Effective primary landmark after Eq. 2 (None: the instruction has none).
    pub z: Option<usize>,
    pub landmark: Option<String>,
    pub advanced: bool,
    /// Eq. 2's P_z of the landmark current before the step.
    pub p_current: f32,
    /// E_l's S_la and S_co (Eq. 4).
    pub s_la: f32,
    pub s_co: Vec<f32>,
    /// Eq. 5 per view, clockwise from straight ahead.
    pub p_u: Vec<f32>,
    /// Eq. 3's P_la per view, clockwise.
    pub p_la: Vec<f32>,
}

/// One episode's landmark state (in its `EpisodeState`).
pub struct LandmarkEpisode {
    tracker: LandmarkTracker,
    names: Vec<String>,
    instruction: Vec<f32>,
    current: Option<Arc<CorrectedLandmarks>>,
    history: Vec<LandmarkStepTrace>,
}

pub struct LandmarkScorer {
    pub clip_image: Arc<ViewEncoder>,
    pub clip_text: Arc<Model>,
    pub tokenizer: Arc<TextTokenizer>,
    /// E_l.
    pub scorer: Arc<Model>,
    pub params: LandmarkParams,
    pub timings: Arc<Timings>,
    text_cache: Mutex<HashMap<String, Arc<Vec<f32>>>>,
}

impl LandmarkScorer {
    pub fn new(clip_image: Arc<ViewEncoder>, clip_text: Arc<Model>, tokenizer: Arc<TextTokenizer>, scorer: Arc<Model>, params: LandmarkParams, timings: Arc<Timings>) -> Self {
        LandmarkScorer { clip_image, clip_text, tokenizer, scorer, params, timings, text_cache: Mutex::new(HashMap::new()) }
    }

    /// CLIP text feature of one phrase. One phrase per call (batch 1), so a phrase's feature
    /// never depends on which other phrases happened to be encoded with it.
    pub fn text_feature(&self, text: &str) -> Result<Arc<Vec<f32>>, AgentError> {
        if let Some(f) = self.text_cache.lock().map_err(|_| err("text cache poisoned"))?.get(text) {
            return Ok(f.clone());
        }
        let (ids, _) = self.tokenizer.encode_batch(&[text]).map_err(model_err)?;
        let out = self.clip_text.run_one(&[("input_ids", &ids)], "text_features").map_err(model_err)?;
        let f = Arc::new(out.into_f32().unwrap_or_default());
        if f.len() != CLIP_DIM {
            return Err(err(format!("clip_text returned {} values for one text", f.len())));
        }
        self.text_cache.lock().map_err(|_| err("text cache poisoned"))?.insert(text.to_string(), f.clone());
        Ok(f)
    }

    /// The episode's landmarks as text features, truncated as `params` says (the first
    /// `max_primary` annotations, then those without a text feature dropped).
    pub fn instruction_landmarks(&self, episode: &Episode) -> Result<(InstructionLandmarks, Vec<String>), AgentError> {
        let n = episode.landmarks.len().min(self.params.max_primary);
        let mut primary = Vec::with_capacity(n);
        let mut co = Vec::with_capacity(n);
        let mut names = Vec::with_capacity(n);
        for lm in episode.landmarks.iter().take(n) {
            let f = self.text_feature(&lm.name)?;
            // A phrase the text tower maps to the zero vector (the synthetic stand-in's room
            // words; never a real CLIP) has no cosine with anything, so Eq. 2 could never
            // leave it nor reach it: it cannot be grounded and is left out.
            if f.iter().map(|&v| f64::from(v) * f64::from(v)).sum::<f64>() < 1e-12 {
                continue;
            }
            primary.push(f.to_vec());
            co.push(lm.co_occurring.iter().take(self.params.num_co).map(|c| self.text_feature(c).map(|f| f.to_vec())).collect::<Result<Vec<_>, _>>()?);
            names.push(lm.name.clone());
        }
        Ok((InstructionLandmarks::new(CLIP_DIM, primary, co, &self.params).map_err(err)?, names))
    }

    /// Open an episode's landmark state (replacing any left in `state`).
    pub fn begin(&self, state: &mut EpisodeState, episode: &Episode) -> Result<(), AgentError> {
        let t0 = Instant::now();
        let (lm, names) = self.instruction_landmarks(episode)?;
        let instruction = self.text_feature(&episode.instruction.instruction_text)?.to_vec();
        let tracker = LandmarkTracker::new(lm, &self.params).map_err(err)?;
        self.timings.add(Stage::Text, t0.elapsed());
        state.insert(LandmarkEpisode { tracker, names, instruction, current: None, history: Vec::new() });
        Ok(())
    }

    /// Close an episode's landmark state: its per-step trace.
    pub fn end(&self, state: &mut EpisodeState) -> Vec<LandmarkStepTrace> {
        state.remove::<LandmarkEpisode>().map(|s| s.history).unwrap_or_default()
    }

    /// F_U of the episode's latest step (clockwise views), if a step ran.
    pub fn current(&self, state: &EpisodeState) -> Option<Arc<CorrectedLandmarks>> {
        state.get::<LandmarkEpisode>()?.current.clone()
    }

    /// The effective landmark index of a running episode.
    pub fn effective(&self, state: &EpisodeState) -> Option<usize> {
        state.get::<LandmarkEpisode>()?.tracker.effective()
    }

    /// One planning step: Eq. 2 advances the tracker, then Eq. 3-6 on this panorama.
    pub fn step(&self, step: &mut StepCtx, episode: &Episode) -> Result<Arc<CorrectedLandmarks>, AgentError> {
        self.step_on(step.episode, step.env, step.pano, step.cache, episode)
    }

    /// [`LandmarkScorer::step`] for a caller that holds the pieces of a step, not a `StepCtx`.
    pub fn step_on(&self, state: &mut EpisodeState, env: &ReplayEnv, pano: &mut Panorama, cache: &FeatureCache, episode: &Episode) -> Result<Arc<CorrectedLandmarks>, AgentError> {
        let t0 = Instant::now();
        let views = pano.features(env, &self.clip_image, cache)?;
        self.timings.add(Stage::Encoders, t0.elapsed());
        let t1 = Instant::now();
        let mut flat = Vec::with_capacity(views.len() * CLIP_DIM);
        for v in &views {
            let d = v.as_f32().ok_or_else(|| err("clip_image features must be float32"))?;
            if d.len() != CLIP_DIM {
                return Err(err(format!("clip_image gave {} values per view", d.len())));
            }
            flat.extend_from_slice(d);
        }
        // a caller that did not open the episode (a stage used on its own)
        if state.get::<LandmarkEpisode>().is_none() {
            self.begin(state, episode)?;
        }
        let st = state.get_mut::<LandmarkEpisode>().ok_or_else(|| err("landmark state lost"))?;
        let c = Arc::new(self.score(st, &flat)?);
        st.current = Some(c.clone());
        self.timings.add(Stage::Waypoints, t1.elapsed());
        Ok(c)
    }

    fn score(&self, st: &mut LandmarkEpisode, views: &[f32]) -> Result<CorrectedLandmarks, AgentError> {
        let f_o = panorama_feature(views, CLIP_DIM).map_err(err)?;
        let tr = st.tracker.observe(&f_o).map_err(err)?;
        let probs = st.tracker.view_probabilities(views).map_err(err)?;
        let z = st.tracker.effective();
        let (s_la, s_co) = match z.and_then(|z| st.tracker.landmarks().primary(z).map(|p| (z, p))) {
            Some((z, f_la)) => {
                let co = st.tracker.landmarks().co(z);
                let k = 1 + co.len();
                let mut lm = Vec::with_capacity(k * CLIP_DIM);
                lm.extend_from_slice(f_la);
                co.iter().for_each(|c| lm.extend_from_slice(c));
                let t = |r: Result<Tensor, crate::models::ModelError>| r.map_err(model_err);
                let text = t(Tensor::f32(vec![1, CLIP_DIM], st.instruction.clone()))?;
                let image = t(Tensor::f32(vec![1, CLIP_DIM], f_o.clone()))?;
                let lmt = t(Tensor::f32(vec![1, k, CLIP_DIM], lm))?;
                let scores = self.scorer.run_one(&[("text_features", &text), ("image_features", &image), ("landmark_features", &lmt)], "scores").map_err(model_err)?;
                let s = scores.as_f32().unwrap_or(&[]);
                if s.len() != k {
                    return Err(err(format!("landmark_scorer returned {} scores for {k} landmarks", s.len())));
                }
                (s[0], s[1..].to_vec())
            }
            None => (0.0, Vec::new()),
        };
        let c = st.tracker.correct(&probs, s_la, &s_co).map_err(err)?;
        st.history.push(LandmarkStepTrace {
            step: st.history.len(),
            z,
            landmark: z.and_then(|z| st.names.get(z).cloned()),
            advanced: tr.advanced,
            p_current: tr.p_current,
            s_la,
            s_co,
            p_u: c.probability.clone(),
            p_la: probs.primary.clone(),
        });
        Ok(c)
    }
}

/// Mean of the per-view F_U rows: a visited node's landmark feature.
pub fn mean_rows(c: &CorrectedLandmarks) -> Vec<f32> {
    let mut m = vec![0f64; c.dim];
    for row in c.features.chunks_exact(c.dim.max(1)) {
        m.iter_mut().zip(row).for_each(|(a, &v)| *a += f64::from(v));
    }
    m.into_iter().map(|a| (a / c.n_views.max(1) as f64) as f32).collect()
}

/// F_U of clockwise view `i`.
pub fn view_row(c: &CorrectedLandmarks, i: usize) -> Vec<f32> {
    c.features.get(i * c.dim..(i + 1) * c.dim).map(<[f32]>::to_vec).unwrap_or_else(|| vec![0.0; c.dim])
}
