//! `daji train probe`: which behaviour DAJI-Flow generates for each instruction, without the
//! simulator. Flow's history is the latents Act executes, which are Flow's own chunks, so an
//! open-loop rollout of the generator shows what it plans in a closed-loop run, in minutes
//! instead of the lockstep evaluation's half hour, and tells a text-conditioning failure
//! from an Act failure. Each generated chunk is labelled with the behaviour of its nearest
//! chunk of the latent dataset (single-behaviour sequences, every phase of the gait).

use std::path::Path;

use daji_msgs::{ExecutedIntent, LATENT_DIM};
use serde::Serialize;

use super::flow::LatentData;
use crate::phrases::{phrasings, PhrasingSet, Split};
use daji_control::intent::{ChunkDue, IntentSource};
use daji_flow::{FlowGenerator, FlowParams};

/// Frames skipped at the start of a single-behaviour sequence (its start from standing).
const SETTLE: usize = 100;
/// Stride between library chunks (a few per gait cycle).
const STRIDE: usize = 5;

/// Where a probe rollout starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Start {
    /// No history (a fresh robot, as every evaluation rollout starts).
    Empty,
    /// 120 frames of `from`'s own latents (an instruction switch).
    From(usize),
}

#[derive(Debug, Clone, Serialize)]
pub struct ProbeRow {
    pub behaviour: String,
    pub start: String,
    pub text: String,
    /// Nearest-neighbour behaviour of every generated chunk, in order.
    pub labels: Vec<String>,
    /// Fraction of chunks labelled `behaviour` (all, and the second half).
    pub hit: f64,
    pub hit_late: f64,
}

/// Chunks of the single-behaviour sequences with their behaviour: the nearest-neighbour
/// library.
pub struct Library {
    chunks: Vec<(usize, Vec<f32>)>,
    chunk_len: usize,
}

impl Library {
    pub fn new(data: &LatentData, chunk_len: usize) -> Self {
        let d = data.d_z;
        let mut chunks = Vec::new();
        for (z, lab) in pure(data) {
            let rows = lab.len();
            let mut t = SETTLE;
            while t + chunk_len <= rows {
                chunks.push((lab[0], z[t * d..(t + chunk_len) * d].to_vec()));
                t += STRIDE;
            }
        }
        Self { chunks, chunk_len }
    }

    /// The behaviour of the library chunk nearest to `c` (squared distance).
    pub fn nearest(&self, c: &[f32]) -> usize {
        let mut best = (f32::INFINITY, 0);
        for (b, x) in &self.chunks {
            let d: f32 = x.iter().zip(c).map(|(a, b)| (a - b) * (a - b)).sum();
            if d < best.0 {
                best = (d, *b);
            }
        }
        best.1
    }
}

/// The sequences that hold one behaviour throughout.
fn pure(data: &LatentData) -> impl Iterator<Item = &(Vec<f32>, Vec<usize>)> {
    data.sequences
        .iter()
        .filter(|(_, lab)| !lab.is_empty() && lab.iter().all(|&l| l == lab[0]))
}

/// Accuracy of the nearest-neighbour labels on the dataset's own switch sequences (frames
/// well inside a segment), so the probe's numbers can be read against it; None when the
/// dataset has no such chunk.
pub fn calibration(data: &LatentData, lib: &Library) -> Option<f64> {
    let d = data.d_z;
    let l = lib.chunk_len;
    let (mut hit, mut n) = (0usize, 0usize);
    for (z, lab) in data
        .sequences
        .iter()
        .filter(|(_, lab)| lab.iter().any(|&x| x != lab[0]))
    {
        let mut t = 50;
        while t + l <= lab.len() {
            // At least 1 s into a segment that lasts the whole chunk.
            let a = t - 50;
            if lab[a..t + l].iter().all(|&x| x == lab[t]) {
                hit += usize::from(lib.nearest(&z[t * d..(t + l) * d]) == lab[t]);
                n += 1;
            }
            t += 4 * l;
        }
    }
    (n > 0).then(|| hit as f64 / n as f64)
}

/// Open-loop rollouts of `model` for every behaviour from every start in `starts`, with one
/// phrasing per start (rotating through them) or, with `every_phrasing`, each of them.
#[allow(clippy::too_many_arguments)]
pub fn probe(
    model: &Path,
    data: &LatentData,
    set: &PhrasingSet,
    chunks: usize,
    starts: &[Start],
    guidance: Option<f64>,
    seed: u64,
    every_phrasing: bool,
    sentence_only: bool,
) -> anyhow::Result<Vec<ProbeRow>> {
    let p = FlowParams {
        model: model.to_path_buf(),
        default_instruction: "stand still".into(),
        seed,
        lead_chunks: 1,
        control_hz: 50.0,
        guidance,
        sentence_only,
        switch: Default::default(),
        switch_blend: 0,
        understanding_check: false,
    };
    let mut gen = FlowGenerator::load(&p, Path::new("."))?;
    let a = gen.model.manifest.arch.clone();
    anyhow::ensure!(
        a.d_z == data.d_z && a.d_z == LATENT_DIM,
        "model d_z {} vs dataset d_z {}",
        a.d_z,
        data.d_z
    );
    let lib = Library::new(data, a.chunk_len);
    let dt = gen.dt_ns();
    let seqs: Vec<_> = pure(data).collect();
    let history = |b: usize| {
        seqs.iter().find(|(_, lab)| lab[0] == b).map(|(z, lab)| {
            // max_obs frames well into the sequence (fewer in a short dataset).
            let end = lab.len().min(SETTLE + 17 * a.chunk_len + a.max_obs);
            z[end.saturating_sub(a.max_obs) * a.d_z..end * a.d_z].to_vec()
        })
    };
    let mut rows = Vec::new();
    for (bi, b) in data.behaviours.iter().enumerate() {
        let texts = set.phrasings(b);
        if texts.is_empty() {
            // A user's file may leave behaviours out.
            continue;
        }
        // One phrasing per start (rotating), or every phrasing from every start.
        let runs = (0..starts.len()).flat_map(|si| {
            let own = si % texts.len();
            let ps = if every_phrasing {
                0..texts.len()
            } else {
                own..own + 1
            };
            ps.map(move |pi| (si, pi))
        });
        for (si, pi) in runs {
            let (start, text) = (&starts[si], texts[pi]);
            let run = (bi * 31 + si) as u64 + if every_phrasing { 1000 * pi as u64 } else { 0 };
            gen.clear_history();
            gen.set_seed(seed ^ run.wrapping_mul(0x9E37_79B9));
            let mut frame0 = 0u64;
            if let Start::From(f) = start {
                let h = history(*f).ok_or_else(|| {
                    anyhow::anyhow!("no single-behaviour sequence of {}", data.behaviours[*f])
                })?;
                for (k, z) in h.chunks(a.d_z).enumerate() {
                    let mut e: ExecutedIntent = daji_msgs::Message::zeroed();
                    e.robot_time_ns = k as u64 * dt;
                    e.source = IntentSource::Chunk as u32;
                    e.latent.copy_from_slice(z);
                    gen.observe(&e);
                }
                frame0 = (h.len() / a.d_z) as u64;
            }
            gen.set_instruction(1, text)?;
            let mut labels = Vec::with_capacity(chunks);
            for k in 0..chunks as u64 {
                let c = gen.generate(ChunkDue {
                    chunk_index: k,
                    first_frame_ns: (frame0 + k * a.chunk_len as u64) * dt,
                })?;
                let flat: Vec<f32> = c.latents.iter().flatten().copied().collect();
                labels.push(lib.nearest(&flat));
            }
            let frac =
                |s: &[usize]| s.iter().filter(|&&l| l == bi).count() as f64 / s.len().max(1) as f64;
            rows.push(ProbeRow {
                behaviour: b.clone(),
                start: match start {
                    Start::Empty => "empty".into(),
                    Start::From(f) => data.behaviours[*f].clone(),
                },
                text: text.to_string(),
                hit: frac(&labels),
                hit_late: frac(&labels[chunks / 2..]),
                labels: labels.iter().map(|&l| data.behaviours[l].clone()).collect(),
            });
        }
    }
    Ok(rows)
}

/// How far apart the model's text encoder puts the behaviours' phrasings, in the features
/// the pooled-text branch reads (the mean of the token features).
#[derive(Debug, Clone, Serialize)]
pub struct TextSimilarity {
    pub behaviour: String,
    /// Mean cosine between two different phrasings of this behaviour.
    pub within: f64,
    /// The other behaviour whose mean feature is nearest to this one's, and that cosine.
    pub nearest: String,
    pub nearest_cos: f64,
    /// Share of this behaviour's phrasings whose nearest training-phrasing mean (cosine) is
    /// this behaviour's (a training phrasing is left out of its own mean): how well a fixed
    /// nearest-mean read-out of these features already tells the behaviours apart.
    pub nearest_mean_hit: f64,
}

/// [`TextSimilarity`] of every behaviour of `behaviours` that `set` has phrasings for, with
/// the text encoder the manifest of `model` names.
pub fn text_similarity(
    model: &Path,
    behaviours: &[String],
    set: &PhrasingSet,
) -> anyhow::Result<Vec<TextSimilarity>> {
    let is_train = matches!(set, PhrasingSet::Builtin(Split::Train));
    let m = daji_flow::model::FlowModel::load(model)?;
    let dir = m.file.parent().unwrap_or(Path::new(".")).to_path_buf();
    let mut enc = daji_flow::text::load(&m.manifest.text, &dir)?;
    let cos = |a: &[f32], b: &[f32]| {
        let dot: f32 = a.iter().zip(b).map(|(x, y)| x * y).sum();
        let n = |v: &[f32]| v.iter().map(|x| x * x).sum::<f32>().sqrt();
        (dot / (n(a) * n(b)).max(1e-12)) as f64
    };
    let mut features =
        |texts_of: &dyn Fn(&str) -> &'static [&'static str]| -> anyhow::Result<Vec<Vec<Vec<f32>>>> {
            behaviours
                .iter()
                .map(|b| {
                    let texts = texts_of(b);
                    texts
                        .iter()
                        .map(|t| Ok(enc.encode(t)?.mean(0)?.to_vec1::<f32>()?))
                        .collect::<anyhow::Result<Vec<_>>>()
                })
                .collect()
        };
    let train: Vec<Vec<Vec<f32>>> = features(&|b| phrasings(b, Split::Train))?;
    anyhow::ensure!(
        train.iter().all(|p| !p.is_empty()),
        "a behaviour has no training phrasings"
    );
    let dim = train[0][0].len();
    let pooled = if is_train {
        train.clone()
    } else {
        features(&|b| set.phrasings(b))?
    };
    // Cosine is scale-free, so sums stand in for means.
    let sum = |f: &[Vec<Vec<f32>>]| -> Vec<Vec<f32>> {
        f.iter()
            .map(|p| {
                let mut m = vec![0.0f32; dim];
                for v in p {
                    m.iter_mut().zip(v).for_each(|(a, b)| *a += b);
                }
                m
            })
            .collect()
    };
    let sums = sum(&train);
    let means = sum(&pooled);
    let nearest_mean = |v: &[f32], own: usize| -> usize {
        (0..behaviours.len())
            .map(|j| {
                let c = if j == own && is_train {
                    let loo: Vec<f32> = sums[j].iter().zip(v).map(|(s, x)| s - x).collect();
                    cos(v, &loo)
                } else {
                    cos(v, &sums[j])
                };
                (j, c)
            })
            .fold(
                (own, f64::NEG_INFINITY),
                |a, x| if x.1 > a.1 { x } else { a },
            )
            .0
    };
    Ok(behaviours
        .iter()
        .enumerate()
        .filter(|(i, _)| !pooled[*i].is_empty())
        .map(|(i, b)| {
            let p = &pooled[i];
            let pairs: Vec<f64> = (0..p.len())
                .flat_map(|j| (j + 1..p.len()).map(move |k| (j, k)))
                .map(|(j, k)| cos(&p[j], &p[k]))
                .collect();
            let (j, c) = (0..behaviours.len())
                .filter(|&j| j != i && !pooled[j].is_empty())
                .map(|j| (j, cos(&means[i], &means[j])))
                .fold((i, f64::NEG_INFINITY), |a, x| if x.1 > a.1 { x } else { a });
            let hits = p.iter().filter(|v| nearest_mean(v, i) == i).count();
            TextSimilarity {
                behaviour: b.clone(),
                within: pairs.iter().sum::<f64>() / pairs.len().max(1) as f64,
                nearest: behaviours[j].clone(),
                nearest_cos: c,
                nearest_mean_hit: hits as f64 / p.len() as f64,
            }
        })
        .collect())
}
