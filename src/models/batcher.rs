//! Cross-episode batching of view-encoder calls: the misses of every episode in flight go
//! through one model call, so a GPU gets 12 views x episodes per call instead of one step's 12.
//!
//! Each (model, input, output) has a queue. An episode's encoder call joins its queue and waits.
//! The queue is run, by whichever waiting thread sees it first, when
//! - it holds `max_views` views, or
//! - every episode in flight is waiting (here or on a view another episode is encoding): no
//!   more views can come, or
//! - its oldest request has waited `linger` (an episode busy with its planner does not hold
//!   the others for longer than that).
//!
//! One call per queue runs at a time; what arrives meanwhile forms the next batch. A view's
//! features do not depend on which batch it was encoded in (the integration test compares
//! records with and without batching), so batching changes speed, never results.

use std::collections::HashMap;
use std::path::Path;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use super::error::{ModelError, Result};
use super::model::Model;
use super::tensor::Tensor;

/// `[runtime] encoder_batch_views` and `encoder_batch_linger_ms`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BatchOptions {
    /// Most views in one model call (a request larger than this runs alone).
    pub max_views: usize,
    /// How long a request waits for others before its queue runs anyway.
    pub linger: Duration,
}

/// What the batched calls looked like, for `agent_stats.feature_cache.cross_episode`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct BatcherStats {
    /// Model calls made and the requests (one planning step's misses each) and views they held.
    pub calls: u64,
    pub requests: u64,
    pub views: u64,
    pub max_views: u64,
    /// Why each call ran: full, every episode waiting, linger expired.
    pub full: u64,
    pub all_waiting: u64,
    pub lingered: u64,
}

impl BatcherStats {
    pub fn json(&self, opts: &BatchOptions) -> serde_json::Value {
        let per = |n: u64| if self.calls == 0 { 0.0 } else { n as f64 / self.calls as f64 };
        serde_json::json!({
            "max_views_option": opts.max_views, "linger_ms": opts.linger.as_secs_f64() * 1e3,
            "model_calls": self.calls, "requests": self.requests, "views": self.views,
            "mean_batch": per(self.views), "mean_requests_per_call": per(self.requests), "max_batch": self.max_views,
            "ran_because": { "full": self.full, "all_waiting": self.all_waiting, "lingered": self.lingered },
        })
    }
}

struct Request {
    id: u64,
    input: Tensor,
}

struct Queue {
    pending: Vec<Request>,
    views: usize,
    oldest: Instant,
    running: bool,
}

#[derive(Default)]
struct State {
    /// Episodes in flight, and how many of their threads wait (for a batch or another's view).
    active: usize,
    waiting: usize,
    queues: HashMap<String, Queue>,
    done: HashMap<u64, Result<Tensor>>,
    next_id: u64,
    stats: BatcherStats,
}

pub struct EncoderBatcher {
    opts: BatchOptions,
    state: Mutex<State>,
    wake: Condvar,
}

impl std::fmt::Debug for EncoderBatcher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EncoderBatcher").field("opts", &self.opts).finish()
    }
}

/// Held while an episode runs: the batcher knows how many episodes could still add views.
pub struct InFlight<'a>(&'a EncoderBatcher);

impl Drop for InFlight<'_> {
    fn drop(&mut self) {
        self.0.lock().active -= 1;
        // the ones left may all be waiting now
        self.0.wake.notify_all();
    }
}

impl EncoderBatcher {
    pub fn new(opts: BatchOptions) -> EncoderBatcher {
        EncoderBatcher { opts: BatchOptions { max_views: opts.max_views.max(1), ..opts }, state: Mutex::new(State::default()), wake: Condvar::new() }
    }

    pub fn options(&self) -> BatchOptions {
        self.opts
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Count an episode as in flight until the guard drops.
    pub fn episode(&self) -> InFlight<'_> {
        self.lock().active += 1;
        InFlight(self)
    }

    pub fn stats(&self) -> BatcherStats {
        self.lock().stats
    }

    /// Run `f` counted as waiting (for a view another episode is encoding), so that the
    /// batches it waits on do not wait for it.
    pub fn waiting<T>(&self, f: impl FnOnce() -> T) -> T {
        self.lock().waiting += 1;
        self.wake.notify_all();
        let out = f();
        self.lock().waiting -= 1;
        out
    }

    /// `model.run_one(&[(input, batch)], output)`, batched with other episodes' calls to the same
    /// model; the rows of `batch` come back in order.
    pub fn run(&self, model: &Model, input: &str, output: &str, batch: Tensor) -> Result<Tensor> {
        let key = format!("{}\u{0}{input}\u{0}{output}", model.path.display());
        self.run_with(key, &model.path, batch, &|b| model.run_one(&[(input, b)], output))
    }

    /// [`run`](Self::run) with the model call given: requests with one `key` share calls, made
    /// by whichever of their threads leads the batch.
    fn run_with(&self, key: String, model: &Path, batch: Tensor, call: &dyn Fn(&Tensor) -> Result<Tensor>) -> Result<Tensor> {
        let rows = *batch.shape.first().ok_or_else(|| ModelError::Invalid("encoder input without a batch axis".into()))?;
        let mut g = self.lock();
        let id = g.next_id;
        g.next_id += 1;
        let q = g.queues.entry(key.clone()).or_insert_with(|| Queue { pending: Vec::new(), views: 0, oldest: Instant::now(), running: false });
        if q.pending.is_empty() {
            q.oldest = Instant::now();
        }
        q.views += rows;
        q.pending.push(Request { id, input: batch });
        g.waiting += 1;
        self.wake.notify_all();
        loop {
            if let Some(r) = g.done.remove(&id) {
                g.waiting -= 1;
                return r;
            }
            let all_waiting = g.waiting >= g.active;
            let q = g.queues.get_mut(&key).expect("a queue outlives its requests");
            let reason = if q.running || q.pending.is_empty() {
                None
            } else if q.views >= self.opts.max_views {
                Some(Reason::Full)
            } else if all_waiting {
                Some(Reason::AllWaiting)
            } else if q.oldest.elapsed() >= self.opts.linger {
                Some(Reason::Lingered)
            } else {
                None
            };
            let Some(reason) = reason else {
                let left = if q.running || q.pending.is_empty() { self.opts.linger } else { self.opts.linger.saturating_sub(q.oldest.elapsed()) };
                g = self.wake.wait_timeout(g, left.max(Duration::from_micros(50))).unwrap_or_else(|e| e.into_inner()).0;
                continue;
            };
            // lead this batch: the oldest requests up to max_views (at least one)
            let mut take = 0;
            let mut views = 0;
            for r in &q.pending {
                let n = r.input.shape[0];
                if take > 0 && views + n > self.opts.max_views {
                    break;
                }
                take += 1;
                views += n;
            }
            let reqs: Vec<Request> = q.pending.drain(..take).collect();
            q.views -= views;
            q.oldest = Instant::now();
            q.running = true;
            let s = &mut g.stats;
            s.calls += 1;
            s.requests += reqs.len() as u64;
            s.views += views as u64;
            s.max_views = s.max_views.max(views as u64);
            match reason {
                Reason::Full => s.full += 1,
                Reason::AllWaiting => s.all_waiting += 1,
                Reason::Lingered => s.lingered += 1,
            }
            // computing is not waiting: the others must not think every episode is stuck
            g.waiting -= 1;
            drop(g);
            let results = run_batch(model, call, &reqs);
            g = self.lock();
            g.waiting += 1;
            g.queues.get_mut(&key).expect("a queue outlives its requests").running = false;
            g.done.extend(results);
            self.wake.notify_all();
        }
    }
}

enum Reason {
    Full,
    AllWaiting,
    Lingered,
}

/// One model call for `reqs`; each request's rows of the output, or the shared error.
fn run_batch(model: &Path, call: &dyn Fn(&Tensor) -> Result<Tensor>, reqs: &[Request]) -> Vec<(u64, Result<Tensor>)> {
    let joined = || -> Result<Tensor> {
        if let [one] = reqs {
            return call(&one.input);
        }
        let parts: Vec<Tensor> = reqs.iter().map(|r| r.input.clone()).collect();
        call(&Tensor::concat(&parts)?)
    };
    match joined().and_then(|out| split(out, reqs)) {
        Ok(parts) => reqs.iter().map(|r| r.id).zip(parts.into_iter().map(Ok)).collect(),
        Err(e) => {
            let views = reqs.iter().map(|r| r.input.shape[0]).sum();
            let e = Arc::new(e);
            reqs.iter().map(|r| (r.id, Err(ModelError::Batch { model: model.to_path_buf(), views, requests: reqs.len(), source: e.clone() }))).collect()
        }
    }
}

/// The output (sum of rows, ...) back into each request's rows.
fn split(out: Tensor, reqs: &[Request]) -> Result<Vec<Tensor>> {
    let total: usize = reqs.iter().map(|r| r.input.shape[0]).sum();
    if out.shape.first() != Some(&total) {
        return Err(ModelError::Invalid(format!("encoder returned {:?} for {total} views", out.shape)));
    }
    if reqs.len() == 1 {
        return Ok(vec![out]);
    }
    let row = out.row_len();
    let rest: Vec<usize> = out.shape[1..].to_vec();
    let data = out.into_f32().ok_or_else(|| ModelError::Invalid("features must be float32".into()))?;
    let mut at = 0;
    reqs.iter()
        .map(|r| {
            let n = r.input.shape[0];
            let mut shape = vec![n];
            shape.extend(&rest);
            let t = Tensor::f32(shape, data[at * row..(at + n) * row].to_vec());
            at += n;
            t
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows(n: usize, v: f32) -> Tensor {
        Tensor::f32(vec![n, 2], (0..2 * n).map(|i| v + i as f32).collect()).unwrap()
    }

    fn double(t: &Tensor) -> Result<Tensor> {
        Tensor::f32(t.shape.clone(), t.as_f32().unwrap().iter().map(|x| 2.0 * x).collect())
    }

    fn batcher(max_views: usize, linger_ms: u64) -> EncoderBatcher {
        EncoderBatcher::new(BatchOptions { max_views, linger: Duration::from_millis(linger_ms) })
    }

    /// `n` episodes in flight (all counted before any submits), each submitting one request of
    /// `k` rows; each checks its rows.
    fn submit_all(b: &EncoderBatcher, n: usize, k: usize) {
        let guards: Vec<InFlight<'_>> = (0..n).map(|_| b.episode()).collect();
        std::thread::scope(|s| {
            for (i, g) in guards.into_iter().enumerate() {
                s.spawn(move || {
                    let _e = g;
                    let input = rows(k, 100.0 * i as f32);
                    let got = b.run_with("m".into(), Path::new("m.onnx"), input.clone(), &double).unwrap();
                    assert_eq!(got, double(&input).unwrap(), "episode {i} got another's rows");
                });
            }
        });
    }

    #[test]
    fn episodes_in_flight_share_one_call_when_all_wait() {
        // a linger of a minute: only "every episode is waiting" can run the batch
        let b = batcher(1000, 60_000);
        submit_all(&b, 4, 3);
        let s = b.stats();
        assert_eq!((s.calls, s.requests, s.views, s.max_views, s.all_waiting), (1, 4, 12, 12, 1));
    }

    #[test]
    fn a_full_queue_runs_without_waiting_for_the_rest() {
        let b = batcher(6, 60_000);
        submit_all(&b, 4, 3);
        let s = b.stats();
        assert_eq!((s.calls, s.views, s.max_views), (2, 12, 6), "{s:?}");
    }

    #[test]
    fn a_busy_episode_holds_the_batch_only_for_the_linger() {
        let b = batcher(1000, 20);
        let _busy = b.episode();
        let _e = b.episode();
        let t = Instant::now();
        let got = b.run_with("m".into(), Path::new("m.onnx"), rows(2, 0.0), &double).unwrap();
        assert!(t.elapsed() >= Duration::from_millis(20));
        assert_eq!(got.shape, vec![2, 2]);
        assert_eq!(b.stats().lingered, 1);
    }

    #[test]
    fn an_episode_waiting_on_another_view_counts_as_waiting() {
        let b = batcher(1000, 60_000);
        let (tx, rx) = std::sync::mpsc::channel::<()>();
        let (g1, g2) = (b.episode(), b.episode());
        std::thread::scope(|s| {
            let b = &b;
            s.spawn(move || {
                let _e = g1;
                // waits for the other episode's result, as a cache slot wait does
                b.waiting(|| rx.recv().unwrap());
            });
            s.spawn(move || {
                let _e = g2;
                b.run_with("m".into(), Path::new("m.onnx"), rows(1, 0.0), &double).unwrap();
                tx.send(()).unwrap();
            });
        });
        let s = b.stats();
        assert_eq!((s.calls, s.all_waiting, s.lingered), (1, 1, 0));
    }

    #[test]
    fn a_failed_call_fails_every_request_in_it_with_the_cause() {
        let b = batcher(1000, 60_000);
        let fail = |_: &Tensor| -> Result<Tensor> { Err(ModelError::Invalid("boom".into())) };
        let guards: Vec<InFlight<'_>> = (0..3).map(|_| b.episode()).collect();
        std::thread::scope(|s| {
            for g in guards {
                let b = &b;
                s.spawn(move || {
                    let _e = g;
                    let err = b.run_with("m".into(), Path::new("m.onnx"), rows(2, 0.0), &fail).unwrap_err();
                    let ModelError::Batch { views, requests, source, .. } = &err else { panic!("{err}") };
                    assert_eq!((*views, *requests), (6, 3));
                    assert_eq!(source.to_string(), "boom");
                });
            }
        });
    }

    #[test]
    fn different_models_are_never_batched_together() {
        let b = batcher(1000, 60_000);
        std::thread::scope(|s| {
            for i in 0..4 {
                let b = &b;
                s.spawn(move || {
                    let _e = b.episode();
                    let key = if i % 2 == 0 { "clip" } else { "depth" };
                    b.run_with(key.into(), Path::new("m.onnx"), rows(3, i as f32), &double).unwrap();
                });
            }
        });
        let s = b.stats();
        assert_eq!(s.requests, 4);
        assert!(s.max_views <= 6 && s.calls >= 2, "{s:?}");
    }
}
