//! Calibrates DAJI-Flow's understanding check (`daji flow scope`): the known phrasings are the
//! ones the model trained on; the threshold is chosen on the validation phrasings and the
//! out-of-scope validation set only (best balanced accuracy: the mean of in-scope accepted and
//! out-of-scope refused); every other set is reported, never used to choose.

use std::path::Path;

use daji_flow::model::FlowModel;
use daji_flow::scope::{pooled, Scope};

use crate::phrases::{out_of_scope, phrasings, training_phrasings, PhraseSets, Split};
use crate::teacher::BEHAVIOURS;

/// One reported set: how many of its texts the check refuses, and for in-scope sets how many
/// it understands as their own behaviour.
#[derive(Debug, Clone)]
pub struct SetFigures {
    pub name: String,
    pub in_scope: bool,
    pub texts: usize,
    pub refused: usize,
    pub right_behaviour: usize,
    /// Refused texts nearest to `stand`: the robot stands for them (a refused "stop" stops).
    pub refused_to_stand: usize,
    /// The refused in-scope texts, or the accepted out-of-scope ones (what went wrong).
    pub wrong: Vec<(String, f32, String)>,
}

/// One judged text: (its behaviour, "" out of scope; the text; score; nearest behaviour).
type Scored = (String, String, f32, String);

/// Balanced accuracy of `t` on (in-scope scores, out-of-scope scores).
fn balanced(t: f32, inside: &[f32], outside: &[f32]) -> f64 {
    let acc = inside.iter().filter(|s| **s >= t).count() as f64 / inside.len().max(1) as f64;
    let rej = outside.iter().filter(|s| **s < t).count() as f64 / outside.len().max(1) as f64;
    (acc + rej) / 2.0
}

/// The threshold with the best balanced accuracy on the two validation sets (the lowest such,
/// so that ties favour understanding).
pub fn choose_threshold(inside: &[f32], outside: &[f32]) -> (f32, f64) {
    let mut all: Vec<f32> = inside.iter().chain(outside).copied().collect();
    all.sort_by(f32::total_cmp);
    let mut best = (all.first().copied().unwrap_or(0.0), f64::MIN);
    for w in all.windows(2) {
        let t = (w[0] + w[1]) / 2.0;
        let b = balanced(t, inside, outside);
        if b > best.1 + 1e-12 {
            best = (t, b);
        }
    }
    best
}

/// Builds the scope of the model in `model_dir` from the phrasings it trained on (`known`)
/// and chooses its threshold; returns it with the figures of every set.
pub fn calibrate(model_dir: &Path, known: PhraseSets) -> anyhow::Result<(Scope, Vec<SetFigures>)> {
    let m = FlowModel::load(model_dir)?;
    let dir = m.file.parent().unwrap_or(Path::new(".")).to_path_buf();
    let mut enc = daji_flow::text::load(&m.manifest.text, &dir)?;
    let encoder = enc.name();
    let mut feature = |t: &str| -> anyhow::Result<Vec<f32>> { pooled(&enc.encode(t)?) };
    let mut rows = Vec::new();
    for b in BEHAVIOURS {
        for p in training_phrasings(b.name, known) {
            rows.push((b.name.to_string(), p.to_string(), feature(p)?));
        }
    }
    anyhow::ensure!(!rows.is_empty(), "no training phrasings");
    let mut scope = Scope::from_known(&encoder, rows, 0.0, String::new());
    let labelled = |split: Split| -> Vec<(String, &'static str)> {
        BEHAVIOURS
            .iter()
            .flat_map(|b| {
                phrasings(b.name, split)
                    .iter()
                    .map(|p| (b.name.to_string(), *p))
            })
            .collect()
    };
    // Scores of every set (the training phrasings each against the others).
    let mut scored: Vec<(String, bool, Vec<Scored>)> = Vec::new();
    let mut train = Vec::new();
    for (i, (b, p)) in scope
        .manifest
        .behaviours
        .clone()
        .into_iter()
        .zip(scope.manifest.phrasings.clone())
        .enumerate()
    {
        let j = scope.judge_except(&feature(&p)?, Some(i));
        train.push((b, p, j.score, j.behaviour));
    }
    scored.push(("training (each against the others)".into(), true, train));
    for split in [Split::Development, Split::Validation, Split::Test] {
        let mut v = Vec::new();
        for (b, p) in labelled(split) {
            let j = scope.judge(&feature(p)?);
            v.push((b, p.to_string(), j.score, j.behaviour));
        }
        scored.push((format!("{} phrasings", split.label()), true, v));
    }
    for split in [Split::Validation, Split::Test] {
        let mut v = Vec::new();
        for p in out_of_scope(split) {
            let j = scope.judge(&feature(p)?);
            v.push((String::new(), p.to_string(), j.score, j.behaviour));
        }
        scored.push((format!("out-of-scope {}", split.label()), false, v));
    }
    let scores = |name: &str| -> Vec<f32> {
        scored
            .iter()
            .find(|s| s.0 == name)
            .map(|s| s.2.iter().map(|r| r.2).collect())
            .unwrap_or_default()
    };
    let (threshold, bal) = choose_threshold(
        &scores("validation phrasings"),
        &scores("out-of-scope validation"),
    );
    scope.manifest.threshold = threshold;
    scope.manifest.provenance = format!(
        "`daji flow scope {}`: the {} training phrasings as known texts (pooled {} features, \
         cosine to the nearest); threshold {threshold:.4} = best balanced accuracy ({:.1} %) on \
         the validation phrasings and data/phrases/out_of_scope_validation.toml",
        model_dir.display(),
        scope.manifest.phrasings.len(),
        encoder,
        100.0 * bal
    );
    let figures = scored
        .into_iter()
        .map(|(name, in_scope, rows)| {
            let refused = rows.iter().filter(|r| r.2 < threshold).count();
            let right = rows.iter().filter(|r| in_scope && r.0 == r.3).count();
            let to_stand = rows
                .iter()
                .filter(|r| r.2 < threshold && r.3 == "stand")
                .count();
            let wrong = rows
                .iter()
                .filter(|r| (r.2 < threshold) == in_scope)
                .map(|r| (r.1.clone(), r.2, r.3.clone()))
                .collect();
            SetFigures {
                name,
                in_scope,
                texts: rows.len(),
                refused,
                right_behaviour: right,
                refused_to_stand: to_stand,
                wrong,
            }
        })
        .collect();
    Ok((scope, figures))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn threshold_separates_when_it_can_and_favours_understanding() {
        let (t, b) = choose_threshold(&[0.6, 0.7, 0.8], &[0.1, 0.2, 0.3]);
        assert!(t > 0.3 && t < 0.6 && (b - 1.0).abs() < 1e-9, "{t} {b}");
        let (t, _) = choose_threshold(&[0.5, 0.9], &[0.4, 0.6]);
        assert!(t <= 0.5 && t > 0.4, "{t}");
    }
}
