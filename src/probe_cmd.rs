//! `daji train probe`: what a DAJI-Flow model generates per behaviour and phrasing, against
//! the latent dataset (the cheap read-out models are chosen with).

use std::path::PathBuf;

use daji_offline::phrases::PhrasingSet;

#[allow(clippy::too_many_arguments)]
pub fn probe(
    model: &std::path::Path,
    data: &std::path::Path,
    set: &PhrasingSet,
    chunks: usize,
    guidance: Option<f64>,
    seed: u64,
    (every_phrasing, sentence_only): (bool, bool),
    json: Option<PathBuf>,
) -> anyhow::Result<()> {
    use daji_offline::train::probe::{calibration, probe, text_similarity, Library, Start};
    anyhow::ensure!(chunks >= 2, "--chunks must be ≥ 2");
    let data = daji_offline::train::flow::LatentData::load(data)?;
    let at = |name: &str| {
        data.behaviours
            .iter()
            .position(|b| b == name)
            .ok_or_else(|| anyhow::anyhow!("the dataset has no behaviour {name}"))
    };
    let starts = [
        Start::Empty,
        Start::From(at("stand")?),
        Start::From(at("walk_forward")?),
    ];
    let cal = calibration(&data, &Library::new(&data, daji_msgs::CHUNK_LEN));
    let rows = probe(
        model,
        &data,
        set,
        chunks,
        &starts,
        guidance,
        seed,
        every_phrasing,
        sentence_only,
    )?;
    println!(
        "probe: {} ({} phrasings), {chunks} chunks per rollout; nearest-chunk labels \
         are right on {} of the dataset's own switch-sequence chunks",
        model.display(),
        set.label(),
        cal.map_or("— (none in this dataset)".into(), |c| format!(
            "{:.1} %",
            100.0 * c
        ))
    );
    println!(
        "{:<15} {:<13} {:>6} {:>6}  {:<32} phrasing",
        "behaviour", "start", "hit%", "late%", "most planned (second half)"
    );
    for r in &rows {
        let late = &r.labels[r.labels.len() / 2..];
        let mut counts: Vec<(usize, &String)> = Vec::new();
        for l in late {
            match counts.iter_mut().find(|(_, b)| *b == l) {
                Some(c) => c.0 += 1,
                None => counts.push((1, l)),
            }
        }
        counts.sort_by_key(|c| std::cmp::Reverse(c.0));
        let top: Vec<String> = counts
            .iter()
            .take(2)
            .map(|(n, b)| format!("{b} {n}"))
            .collect();
        println!(
            "{:<15} {:<13} {:>6.0} {:>6.0}  {:<32} {:?}",
            r.behaviour,
            r.start,
            100.0 * r.hit,
            100.0 * r.hit_late,
            top.join(", "),
            r.text
        );
    }
    let mean = |f: fn(&daji_offline::train::probe::ProbeRow) -> f64| {
        rows.iter().map(f).sum::<f64>() / rows.len().max(1) as f64
    };
    println!(
        "all: hit {:.1} %, second half {:.1} %",
        100.0 * mean(|r| r.hit),
        100.0 * mean(|r| r.hit_late)
    );
    println!(
        "text features ({} phrasings, mean of the token features as the pooled-text \
         branch reads them): cosine between two phrasings of a behaviour, to the nearest \
         other behaviour's mean, and how many phrasings are nearest their own behaviour's \
         training-phrasing mean (leave-one-out for training phrasings)",
        set.label()
    );
    println!(
        "{:<15} {:>7} {:>13}  nearest behaviour (cosine of the means)",
        "behaviour", "within", "nearest-mean"
    );
    let table = text_similarity(model, &data.behaviours, set)?;
    for t in &table {
        println!(
            "{:<15} {:>7.3} {:>12.0}%  {} {:.3}",
            t.behaviour,
            t.within,
            100.0 * t.nearest_mean_hit,
            t.nearest,
            t.nearest_cos
        );
    }
    let hit: f64 = table.iter().map(|t| t.nearest_mean_hit).sum::<f64>() / table.len() as f64;
    println!(
        "nearest-mean read-out of the frozen text features: {:.1} % of the behaviours' phrasings",
        100.0 * hit
    );
    if let Some(p) = json {
        std::fs::write(&p, serde_json::to_string_pretty(&rows)?)?;
        println!("wrote {}", p.display());
    }
    Ok(())
}
