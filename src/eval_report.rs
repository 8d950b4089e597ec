//! `daji eval`'s report: the tables it prints, the JSON and CSV it writes, and the side-by-side
//! comparison of instruction switching.

use std::path::Path;

use daji_offline::eval::{summarize, RolloutResult, Summary};
use daji_offline::segments::{switch_jerk, SwitchJerk};

/// Prints the per-scenario and per-behaviour tables of `results`.
pub fn print(results: &[RolloutResult]) {
    let table = summarize(results);
    println!(
        "{:<9} {:>4} {:>6} {:>6} {:>20} {:>20} {:>8} {:>8} {:>15} {:>15}",
        "scenario",
        "n",
        "succ%",
        "fall%",
        "cmd vx/vy/yaw",
        "got vx/vy/yaw",
        "PJ",
        "MJ",
        "switch PJ/MJ",
        "lat p50/p99 µs"
    );
    for s in &table {
        let v3 = |v: [f64; 3]| format!("{:+.2}/{:+.2}/{:+.2}", v[0], v[1], v[2]);
        let sw = match (s.switch_peak_jerk, s.switch_mean_jerk) {
            (Some(p), Some(m)) => format!("{p:.4}/{m:.4}"),
            _ => "—".into(),
        };
        println!(
            "{:<9} {:>4} {:>6.0} {:>6.0} {:>20} {:>20} {:>8.4} {:>8.4} {:>15} {:>15}",
            s.scenario,
            s.rollouts,
            s.success_pct,
            s.fall_pct,
            v3(s.commanded),
            s.achieved.map_or("—".to_string(), v3),
            s.peak_jerk,
            s.mean_jerk,
            sw,
            format!("{:.1}/{:.1}", s.latency_p50_us, s.latency_p99_us)
        );
    }
    for s in &table {
        if let (Some(j), Some(m)) = (s.joint_error_rad, s.local_mpjpe_m) {
            println!(
                "{:<9} tracking: mean joint error {j:.3} rad, local MPJPE {:.1} mm",
                s.scenario,
                m * 1e3
            );
        }
    }
    let behaviours = table
        .iter()
        .any(|s| s.arm_error_rad.is_some() || s.velocity_error.is_some());
    if behaviours {
        println!(
            "{:<15} {:>6} {:>6} {:>10} {:>10} {:>7}",
            "behaviour", "succ%", "acc%", "vel err", "arm err", "hand r"
        );
        for s in &table {
            let o =
                |v: Option<f64>, u: &str| v.map_or("—".to_string(), |x| format!("{x:.3} {u}"));
            println!(
                "{:<15} {:>6.0} {:>6} {:>10} {:>10} {:>7}",
                s.scenario,
                s.success_pct,
                s.accuracy_pct
                    .map_or("—".to_string(), |x| format!("{x:.0}")),
                o(s.velocity_error, ""),
                o(s.arm_error_rad, "rad"),
                s.hand_correlation
                    .map_or("—".to_string(), |x| format!("{x:.2}"))
            );
        }
        let all = summarize_all(results);
        println!(
            "all behaviours: {} rollouts, success {:.1}%, fall {:.1}%, accuracy {}, velocity error {:.3}, arm error {:.3} rad, PJ {:.4} MJ {:.4}, switch PJ {} MJ {}, latency p50 {:.1} µs p99 {:.1} µs",
            all.rollouts, all.success_pct, all.fall_pct,
            all.accuracy_pct.map_or("—".to_string(), |x| format!("{x:.1}%")),
            all.velocity_error.unwrap_or(f64::NAN),
            all.arm_error_rad.unwrap_or(f64::NAN), all.peak_jerk, all.mean_jerk,
            all.switch_peak_jerk.map_or("—".to_string(), |x| format!("{x:.4}")),
            all.switch_mean_jerk.map_or("—".to_string(), |x| format!("{x:.4}")),
            all.latency_p50_us, all.latency_p99_us
        );
        println!(
            "opposite direction (moved ≥ {} m/s or rad/s against the commanded sign): {} of {} rollouts",
            daji_offline::scoring::OPPOSITE_MIN_SPEED,
            all.opposite,
            all.rollouts
        );
        let refused = results.iter().filter(|r| !r.refused.is_empty()).count();
        if results.iter().any(|r| !r.instructions.is_empty()) {
            println!(
                "refused by the understanding check (not understood): {refused} of {} rollouts",
                results.len()
            );
        }
        print_phrasings(results);
        if let Some(acc) = all.accuracy_pct {
            println!(
                "(accuracy: no fall; walking within ±{:.0} % of each nominal velocity component with its sign, zero components within ±{} m/s or rad/s; gestures: hand-trajectory correlation ≥ {} at the best lag within ±1 s) → {acc:.1}%",
                daji_offline::scoring::VELOCITY_TOLERANCE * 100.0,
                daji_offline::scoring::ZERO_TOLERANCE,
                daji_offline::scoring::HAND_CORRELATION_MIN
            );
        }
    }
    println!("(velocities from t ≥ 3 s after each command change, heading frame; jerk in rad/tick³ on joint positions after t = 3 s, switch jerk within ±0.5 s of command changes; fall: pelvis < 0.5 m or gravity z > −0.8)");
}

/// Per phrasing (language-driven single-behaviour rollouts): how often each one was done.
fn print_phrasings(results: &[RolloutResult]) {
    let mut rows: Vec<(String, String, Vec<&RolloutResult>)> = Vec::new();
    for r in results.iter().filter(|r| r.segments.is_empty()) {
        let Some((_, text)) = r.instructions.first() else {
            continue;
        };
        match rows
            .iter_mut()
            .find(|(s, t, _)| *s == r.scenario && t == text)
        {
            Some(row) => row.2.push(r),
            None => rows.push((r.scenario.clone(), text.clone(), vec![r])),
        }
    }
    if rows.is_empty() {
        return;
    }
    println!(
        "{:<15} {:>4} {:>6} {:>6} {:>9} {:>8}  phrasing",
        "behaviour", "n", "acc%", "fall%", "opposite", "refused"
    );
    for (b, text, rs) in &rows {
        let n = rs.len() as f64;
        let did = rs.iter().filter(|r| r.accurate == Some(true)).count() as f64;
        let fell = rs.iter().filter(|r| r.fell).count() as f64;
        let opp = rs
            .iter()
            .filter(|r| daji_offline::scoring::opposite_direction(r.commanded, r.achieved))
            .count();
        let refused = rs.iter().filter(|r| !r.refused.is_empty()).count();
        println!(
            "{b:<15} {:>4} {:>6.0} {:>6.0} {:>9} {:>8}  {text:?}",
            rs.len(),
            100.0 * did / n,
            100.0 * fell / n,
            opp,
            refused
        );
    }
}

/// Writes `results` as JSON and/or CSV.
pub fn write(
    json: Option<&Path>,
    csv: Option<&Path>,
    controller: &str,
    graph: &Path,
    results: &[RolloutResult],
) -> anyhow::Result<()> {
    if let Some(p) = json {
        let doc = serde_json::json!({ "controller": controller, "graph": graph, "summary": summarize(results), "all": summarize_all(results), "rollouts": results });
        std::fs::write(p, serde_json::to_string_pretty(&doc)?)?;
        println!("wrote {}", p.display());
    }
    if let Some(p) = csv {
        let mut out = String::from("scenario,seed,fell,fall_time_s,cmd_vx,cmd_vy,cmd_yaw,vx,vy,yaw,peak_jerk,mean_jerk,switch_peak_jerk,switch_mean_jerk,joint_error_rad,local_mpjpe_m,latency_p50_us,latency_p99_us\n");
        for r in results {
            let o = |v: Option<f64>| v.map_or(String::new(), |x| x.to_string());
            out += &format!(
                "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
                r.scenario,
                r.seed,
                r.fell,
                o(r.fall_time_s),
                r.commanded[0],
                r.commanded[1],
                r.commanded[2],
                o(r.achieved.map(|a| a[0])),
                o(r.achieved.map(|a| a[1])),
                o(r.achieved.map(|a| a[2])),
                r.peak_jerk,
                r.mean_jerk,
                o(r.switch_peak_jerk),
                o(r.switch_mean_jerk),
                o(r.joint_error_rad),
                o(r.local_mpjpe_m),
                r.latency_p50_us,
                r.latency_p99_us
            );
        }
        std::fs::write(p, out)?;
        println!("wrote {}", p.display());
    }
    Ok(())
}

/// One summary over every rollout (the Table 1 row).
pub fn summarize_all(results: &[RolloutResult]) -> Summary {
    let mut all: Vec<RolloutResult> = results.to_vec();
    for r in &mut all {
        r.scenario = "all".into();
    }
    summarize(&all).remove(0)
}

/// The switch comparison: per controller, success, segment accuracy and the jerk around
/// every switch and around the switches into `stand`.
pub fn print_switch_comparison(rows: &[(String, Vec<RolloutResult>)]) {
    println!(
        "{:<36} {:>6} {:>6} {:>9} {:>16} {:>6} {:>16}",
        "instruction switching (streaming)",
        "up",
        "acc%",
        "switches",
        "switch PJ/MJ",
        "stops",
        "stop PJ/MJ"
    );
    let mut stats: Vec<SwitchJerk> = Vec::new();
    for (name, results) in rows {
        let j = switch_jerk(results.iter().flat_map(|r| &r.segments));
        let up = results.iter().filter(|r| !r.fell).count();
        println!(
            "{:<36} {:>6} {:>6.1} {:>9} {:>16} {:>6} {:>16}",
            name,
            format!("{up}/{}", results.len()),
            j.accuracy_pct,
            j.switches,
            format!("{:.4}/{:.4}", j.peak, j.mean),
            j.stops,
            format!("{:.4}/{:.4}", j.stop_peak, j.stop_mean),
        );
        stats.push(j);
    }
    let base = rows.iter().position(|(name, _)| name.contains("boundary"));
    for (i, (name, _)) in rows.iter().enumerate() {
        let Some(b) = base.filter(|b| *b != i && name.starts_with("DAJI")) else {
            continue;
        };
        let (imm, bnd) = (&stats[i], &stats[b]);
        println!(
            "{name} vs boundary: switch PJ {:+.1} %, MJ {:+.1} %; stop PJ {:+.1} %, MJ {:+.1} %; accuracy {:+.1} points",
            100.0 * (imm.peak / bnd.peak - 1.0),
            100.0 * (imm.mean / bnd.mean - 1.0),
            100.0 * (imm.stop_peak / bnd.stop_peak - 1.0),
            100.0 * (imm.stop_mean / bnd.stop_mean - 1.0),
            imm.accuracy_pct - bnd.accuracy_pct
        );
    }
    println!("(switch PJ/MJ: mean over switches of the peak and mean joint jerk, rad/tick³, within ±0.5 s of each instruction switch; stops: switches into stand; accuracy: segments whose behaviour was done, velocity from 3 s into the segment)");
}
