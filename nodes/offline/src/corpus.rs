//! The generated training corpus: sentences built from `data/phrases/lexicon.toml` (frames of
//! verbs, directions, body parts, adverbs and politeness per behaviour), so that DAJI-Flow
//! learns the language around each behaviour, not 23 fixed sentences. One implementation,
//! used by training, the understanding check's calibration and `daji train corpus`.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::OnceLock;

use serde::Deserialize;

use crate::teacher::BEHAVIOURS;
use daji_msgs::Rng;

const LEXICON: (&str, &str) = (
    "lexicon.toml",
    include_str!("../../../data/phrases/lexicon.toml"),
);

/// Expansions of one frame past this many mean a lexicon that multiplies out of hand.
const MAX_EXPANSIONS: usize = 200_000;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Lexicon {
    role: String,
    per_behaviour: usize,
    seed: u64,
    p_before: f64,
    p_after: f64,
    before: Vec<String>,
    after: Vec<String>,
    slots: BTreeMap<String, Vec<String>>,
    frames: BTreeMap<String, Vec<String>>,
}

/// Every sentence `template` stands for: `{slot}` takes each entry of the slot (itself
/// expanded), `{a|b}` each alternative; spaces normalised.
fn expand(
    template: &str,
    slots: &BTreeMap<String, Vec<String>>,
    depth: usize,
) -> Result<Vec<String>, String> {
    Ok(expand_raw(template, slots, depth)?
        .iter()
        .map(|s| tidy(s))
        .collect())
}

/// [`expand`] with the spacing as written (parts are joined before tidying).
fn expand_raw(
    template: &str,
    slots: &BTreeMap<String, Vec<String>>,
    depth: usize,
) -> Result<Vec<String>, String> {
    if depth > 8 {
        return Err(format!("{template:?}: slots nest more than 8 deep"));
    }
    let Some(open) = template.find('{') else {
        return Ok(vec![template.to_string()]);
    };
    let close = template[open..]
        .find('}')
        .map(|c| open + c)
        .ok_or_else(|| format!("{template:?}: a {{ without its }}"))?;
    let inner = &template[open + 1..close];
    let choices: Vec<String> = if inner.contains('|') {
        inner.split('|').map(str::to_string).collect()
    } else {
        let slot = slots
            .get(inner)
            .ok_or_else(|| format!("{template:?}: no slot named {inner:?}"))?;
        let mut all = Vec::new();
        for s in slot {
            all.extend(expand_raw(s, slots, depth + 1)?);
        }
        all
    };
    let (head, tail) = (&template[..open], &template[close + 1..]);
    let rest = expand_raw(tail, slots, depth)?;
    let mut out = Vec::with_capacity(choices.len() * rest.len());
    for c in &choices {
        for r in &rest {
            out.push(format!("{head}{c}{r}"));
            if out.len() > MAX_EXPANSIONS {
                return Err(format!(
                    "{template:?}: more than {MAX_EXPANSIONS} sentences; split the frame"
                ));
            }
        }
    }
    Ok(out)
}

/// Single spaces, none before a comma, none at the ends.
fn tidy(s: &str) -> String {
    s.split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
        .replace(" ,", ",")
}

/// Lower-cased sentences of every held-out file.
fn held_out() -> Result<BTreeSet<String>, String> {
    let mut out = BTreeSet::new();
    for (name, text) in crate::phrase_files::held_out_files() {
        let doc: toml::Table = toml::from_str(text).map_err(|e| format!("{name}: {e}"))?;
        for (k, v) in doc {
            if k == "role" {
                continue;
            }
            let list = v
                .as_array()
                .ok_or_else(|| format!("{name}: {k}: expected a list"))?;
            out.extend(
                list.iter()
                    .filter_map(|p| p.as_str())
                    .map(str::to_lowercase),
            );
        }
    }
    Ok(out)
}

/// The corpus: behaviour → generated sentences, in generation order.
pub type Corpus = BTreeMap<String, Vec<String>>;

/// Generates the corpus from a lexicon's text (`name` for errors).
fn generate(name: &str, text: &str) -> Result<Corpus, String> {
    let lex: Lexicon = toml::from_str(text).map_err(|e| format!("{name}: {e}"))?;
    if lex.role != "lexicon" {
        return Err(format!("{name}: role {:?}, expected \"lexicon\"", lex.role));
    }
    for b in lex.frames.keys() {
        if !BEHAVIOURS.iter().any(|k| k.name == b) {
            return Err(format!("{name}: frames for unknown behaviour {b:?}"));
        }
    }
    let held = held_out()?;
    let mut rng = Rng::new(lex.seed);
    let mut corpus = Corpus::new();
    let mut owner: BTreeMap<String, &str> = BTreeMap::new();
    for beh in BEHAVIOURS {
        let frames = lex
            .frames
            .get(beh.name)
            .ok_or_else(|| format!("{name}: no frames for {}", beh.name))?;
        let mut expanded = Vec::new();
        for f in frames {
            let e = expand(f, &lex.slots, 0).map_err(|e| format!("{name}: {}: {e}", beh.name))?;
            expanded.push(e);
        }
        // Every expansion belongs to this behaviour alone, wherever it is drawn.
        for s in expanded.iter().flatten() {
            if let Some(other) = owner.insert(s.clone(), beh.name) {
                if other != beh.name {
                    return Err(format!(
                        "{name}: {s:?} is generated for both {other} and {}",
                        beh.name
                    ));
                }
            }
        }
        let pick = |rng: &mut Rng, list: &[String]| -> String {
            list[(rng.next_u64() % list.len() as u64) as usize].clone()
        };
        let mut chosen: Vec<String> = Vec::new();
        let mut seen = BTreeSet::new();
        let mut tries = 0;
        while chosen.len() < lex.per_behaviour && tries < lex.per_behaviour * 50 {
            tries += 1;
            let frame = &expanded[(rng.next_u64() % expanded.len() as u64) as usize];
            let mut s = pick(&mut rng, frame);
            // Openings address the robot: not before a description ("a person walks").
            let described = s.starts_with("a person");
            if rng.uniform() < lex.p_before && !lex.before.is_empty() && !described {
                s = format!("{} {s}", pick(&mut rng, &lex.before));
            }
            if rng.uniform() < lex.p_after && !lex.after.is_empty() {
                s = format!("{s} {}", pick(&mut rng, &lex.after));
            }
            let s = tidy(&s);
            if held.contains(&s.to_lowercase()) || !seen.insert(s.clone()) {
                continue;
            }
            chosen.push(s);
        }
        if chosen.len() < lex.per_behaviour {
            return Err(format!(
                "{name}: {} has only {} distinct sentences; per_behaviour is {}",
                beh.name,
                chosen.len(),
                lex.per_behaviour
            ));
        }
        corpus.insert(beh.name.to_string(), chosen);
    }
    Ok(corpus)
}

/// The built-in lexicon's corpus, generated once.
pub fn corpus() -> &'static Corpus {
    static CORPUS: OnceLock<Corpus> = OnceLock::new();
    CORPUS.get_or_init(|| {
        let (name, text) = LEXICON;
        generate(name, text).unwrap_or_else(|e| panic!("built-in lexicon: {e}"))
    })
}

/// `behaviour`'s generated sentences (empty for an unknown behaviour).
pub fn sentences(behaviour: &str) -> &'static [String] {
    corpus().get(behaviour).map_or(&[], Vec::as_slice)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_lexicon_generates_distinct_sentences_for_every_behaviour_and_none_held_out() {
        let c = corpus();
        let held = held_out().unwrap();
        let mut all = BTreeSet::new();
        for b in BEHAVIOURS {
            let s = sentences(b.name);
            assert!(s.len() >= 200, "{}: {}", b.name, s.len());
            for p in s {
                assert!(!held.contains(&p.to_lowercase()), "{p:?} is held out");
                assert!(all.insert(p.clone()), "{p:?} twice");
                daji_msgs::Instruction::new(0, p, 0, 0).unwrap();
            }
        }
        assert_eq!(c.len(), BEHAVIOURS.len());
        // Reproducible: the same lexicon gives the same corpus.
        let (name, text) = LEXICON;
        assert_eq!(&generate(name, text).unwrap(), c);
    }

    #[test]
    fn frames_expand_slots_and_alternatives() {
        let slots = BTreeMap::from([(
            "dir".to_string(),
            vec!["left".to_string(), "{to the|} right".to_string()],
        )]);
        let mut e = expand("turn {dir} {|now}", &slots, 0).unwrap();
        e.sort();
        assert_eq!(
            e,
            [
                "turn left",
                "turn left now",
                "turn right",
                "turn right now",
                "turn to the right",
                "turn to the right now"
            ]
        );
        assert!(expand("turn {nowhere}", &slots, 0)
            .unwrap_err()
            .contains("no slot named \"nowhere\""));
        assert!(expand("turn {left", &slots, 0)
            .unwrap_err()
            .contains("without"));
    }

    #[test]
    fn a_sentence_under_two_behaviours_is_refused() {
        let lex = r#"
role = "lexicon"
per_behaviour = 1
seed = 1
p_before = 0.0
p_after = 0.0
before = []
after = []
[slots]
[frames]
stand = ["wait"]
walk_forward = ["wait"]
"#;
        let e = generate("x.toml", lex).unwrap_err();
        assert!(e.contains("\"wait\" is generated for both"), "{e}");
    }
}
