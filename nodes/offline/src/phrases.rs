//! Natural-language phrasings of every teacher behaviour: the text half of DAJI-Flow's
//! text–intent pairs. They are data (`data/phrases/*.toml`, one file per role, built into the
//! binary): the phrasings training samples from, and three sets training never sees — the
//! validation set choices are made on, the development set the recipe was tuned on, and the
//! test set that is only reported.

use std::collections::BTreeMap;
use std::sync::OnceLock;

use serde::Deserialize;

use crate::phrase_files::{HELD_OUT_FILES, OUT_OF_SCOPE_FILES, TRAIN_FILE};
use crate::teacher::BEHAVIOURS;

/// Behaviour name → phrasings, in file order.
type Table = BTreeMap<String, Vec<&'static str>>;

/// A set file: its role and its table (the training file's tables are its tiers).
#[derive(Deserialize)]
struct SetFile {
    role: String,
    #[serde(flatten)]
    rest: toml::Table,
}

/// The four phrasing files, parsed once.
struct Phrasebook {
    tiers: [Table; 3],
    held_out: [Table; 3],
}

/// The training file's tiers, in the order `--extra-phrasings` / `--more-phrasings` add them.
const TIERS: [&str; 3] = ["base", "extra", "more"];

/// Parses a `behaviour = ["phrasing", …]` table (strings live for the process).
fn table(file: &str, value: &toml::Value) -> Result<Table, String> {
    let t = value
        .as_table()
        .ok_or_else(|| format!("{file}: expected a table of behaviour = [phrasings]"))?;
    let mut out = Table::new();
    for (b, v) in t {
        let list = v
            .as_array()
            .ok_or_else(|| format!("{file}: {b}: expected a list of phrasings"))?;
        let mut ps = Vec::with_capacity(list.len());
        for p in list {
            let p = p
                .as_str()
                .ok_or_else(|| format!("{file}: {b}: every phrasing must be a string"))?;
            ps.push(&*Box::leak(p.to_owned().into_boxed_str()));
        }
        out.insert(b.clone(), ps);
    }
    Ok(out)
}

fn parse(file: &str, text: &str) -> Result<SetFile, String> {
    toml::from_str(text).map_err(|e| format!("{file}: {e}"))
}

fn load() -> Result<Phrasebook, String> {
    let (name, text) = TRAIN_FILE;
    let train = parse(name, text)?;
    let mut tiers: [Table; 3] = Default::default();
    for (tier, key) in tiers.iter_mut().zip(TIERS) {
        let v = train
            .rest
            .get(key)
            .ok_or_else(|| format!("{name}: no [{key}] table"))?;
        *tier = table(name, v)?;
    }
    let mut held_out: [Table; 3] = Default::default();
    for (set, (name, text)) in held_out.iter_mut().zip(HELD_OUT_FILES) {
        let f = parse(name, text)?;
        *set = table(name, &toml::Value::Table(f.rest))?;
    }
    Ok(Phrasebook { tiers, held_out })
}

fn book() -> &'static Phrasebook {
    static BOOK: OnceLock<Phrasebook> = OnceLock::new();
    BOOK.get_or_init(|| load().unwrap_or_else(|e| panic!("built-in phrasings: {e}")))
}

/// Which phrasings: those training uses, or one of the three sets it never sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Split {
    Train,
    /// Held out; the shipped recipe was tuned on it (reported beside the others).
    Development,
    /// Held out; choices between runs are made on it.
    Validation,
    /// Held out of training and of every choice; reported only.
    Test,
}

impl Split {
    /// From a command line's `--phrasings` value (clap's parser for it, which names the flag).
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "train" => Ok(Self::Train),
            "development" => Ok(Self::Development),
            "validation" => Ok(Self::Validation),
            "test" => Ok(Self::Test),
            p => Err(format!(
                "{p:?}: expected train, development, validation or test"
            )),
        }
    }

    /// How reports name it.
    pub fn label(self) -> &'static str {
        match self {
            Self::Train => "training",
            Self::Development => "development",
            Self::Validation => "validation",
            Self::Test => "test",
        }
    }
}

/// Phrasings to evaluate with: one of the project's sets, or a user's file.
#[derive(Debug, Clone)]
pub enum PhrasingSet {
    Builtin(Split),
    /// A TOML file: `behaviour = ["phrasing", …]` (optionally with `role = "…"`, the
    /// project's own format).
    File {
        path: String,
        table: &'static Table,
    },
}

impl PhrasingSet {
    /// `train`, `development`, `validation`, `test`, or the path of a phrasing file (checked:
    /// known behaviours, non-empty lists of valid instructions).
    pub fn parse(s: &str) -> Result<Self, String> {
        if let Ok(split) = Split::parse(s) {
            return Ok(Self::Builtin(split));
        }
        let path = std::path::Path::new(s);
        if !path.is_file() {
            return Err(format!(
                "{s:?}: expected train, development, validation, test or a phrasing file (TOML: behaviour = [\"phrasing\", …]); no such file"
            ));
        }
        let text = std::fs::read_to_string(path).map_err(|e| format!("{s}: {e}"))?;
        let mut doc: toml::Table = toml::from_str(&text).map_err(|e| format!("{s}: {e}"))?;
        doc.remove("role");
        let t = table(s, &toml::Value::Table(doc))?;
        if t.is_empty() {
            return Err(format!("{s}: no behaviour = [phrasings] entries"));
        }
        for (b, ps) in &t {
            if !BEHAVIOURS.iter().any(|k| k.name == b) {
                return Err(format!(
                    "{s}: unknown behaviour {b:?}; expected one of: {}",
                    BEHAVIOURS
                        .iter()
                        .map(|k| k.name)
                        .collect::<Vec<_>>()
                        .join(", ")
                ));
            }
            if ps.is_empty() {
                return Err(format!("{s}: {b}: an empty list"));
            }
            for p in ps {
                daji_msgs::Instruction::new(0, p, 0, 0)
                    .map_err(|e| format!("{s}: {b}: {p:?}: {e}"))?;
            }
        }
        Ok(Self::File {
            path: s.to_string(),
            table: Box::leak(Box::new(t)),
        })
    }

    /// The phrasings of `behaviour` (empty when the set has none for it).
    pub fn phrasings(&self, behaviour: &str) -> &'static [&'static str] {
        match self {
            Self::Builtin(split) => phrasings(behaviour, *split),
            Self::File { table, .. } => row(table, behaviour),
        }
    }

    /// How reports name it.
    pub fn label(&self) -> String {
        match self {
            Self::Builtin(split) => split.label().to_string(),
            Self::File { path, .. } => path.clone(),
        }
    }

    /// The behaviours it has phrasings for.
    pub fn behaviours(&self) -> Vec<&'static str> {
        BEHAVIOURS
            .iter()
            .map(|b| b.name)
            .filter(|b| !self.phrasings(b).is_empty())
            .collect()
    }
}

/// `behaviour`'s row of a table (empty for an unknown behaviour).
fn row(table: &'static Table, behaviour: &str) -> &'static [&'static str] {
    table.get(behaviour).map_or(&[], Vec::as_slice)
}

/// The phrasings of `behaviour` in `split` (training: the base tier; empty for an unknown
/// behaviour).
pub fn phrasings(behaviour: &str, split: Split) -> &'static [&'static str] {
    let b = book();
    match split {
        Split::Train => row(&b.tiers[0], behaviour),
        Split::Development => row(&b.held_out[0], behaviour),
        Split::Validation => row(&b.held_out[1], behaviour),
        Split::Test => row(&b.held_out[2], behaviour),
    }
}

/// The out-of-scope texts of `split` (validation or test; none for the others).
pub fn out_of_scope(split: Split) -> Vec<&'static str> {
    static SETS: OnceLock<[Vec<&'static str>; 2]> = OnceLock::new();
    let sets = SETS.get_or_init(|| {
        OUT_OF_SCOPE_FILES.map(|(name, text)| {
            let f = parse(name, text).unwrap_or_else(|e| panic!("built-in phrasings: {e}"));
            table(name, &toml::Value::Table(f.rest))
                .unwrap_or_else(|e| panic!("built-in phrasings: {e}"))
                .remove("out_of_scope")
                .unwrap_or_else(|| panic!("{name}: no out_of_scope list"))
        })
    });
    match split {
        Split::Validation => sets[0].clone(),
        Split::Test => sets[1].clone(),
        _ => Vec::new(),
    }
}

/// What training samples phrasings from: tiers of the training file — base (7 per behaviour),
/// plus extra (15), plus more (23) — or all of them and the corpus generated from the lexicon
/// ([`crate::corpus`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PhraseSets {
    Base,
    Extra,
    More,
    Lexicon,
}

impl PhraseSets {
    /// From `daji train flow`'s `--extra-phrasings` / `--more-phrasings` (more implies extra).
    pub fn from_flags(extra: bool, more: bool) -> Self {
        match (extra, more) {
            (_, true) => Self::More,
            (true, false) => Self::Extra,
            (false, false) => Self::Base,
        }
    }

    fn tiers(self) -> usize {
        match self {
            Self::Base => 1,
            Self::Extra => 2,
            Self::More | Self::Lexicon => 3,
        }
    }
}

/// The phrasings training samples for `behaviour` from `sets`.
pub fn training_phrasings(behaviour: &str, sets: PhraseSets) -> Vec<&'static str> {
    let mut out: Vec<&'static str> = book().tiers[..sets.tiers()]
        .iter()
        .flat_map(|t| row(t, behaviour).iter().copied())
        .collect();
    if sets == PhraseSets::Lexicon {
        let written: std::collections::BTreeSet<String> =
            out.iter().map(|p| p.to_lowercase()).collect();
        out.extend(
            crate::corpus::sentences(behaviour)
                .iter()
                .filter(|s| !written.contains(&s.to_lowercase()))
                .map(String::as_str),
        );
    }
    out
}

/// Every behaviour has phrasings in every set, no set names a behaviour the teacher lacks,
/// every file has its role, and no phrasing is in two places.
pub fn check() -> Result<(), String> {
    let b = book();
    for (name, text) in std::iter::once(TRAIN_FILE).chain(HELD_OUT_FILES) {
        let want = name.trim_end_matches(".toml");
        let role = parse(name, text)?.role;
        if role != want {
            return Err(format!("{name}: role {role:?}, expected {want:?}"));
        }
    }
    let tables = b.tiers.iter().chain(b.held_out.iter());
    let mut seen: BTreeMap<&str, usize> = BTreeMap::new();
    for (i, t) in tables.enumerate() {
        for beh in BEHAVIOURS.iter() {
            if row(t, beh.name).is_empty() {
                return Err(format!(
                    "behaviour {} has no phrasings in set {i}",
                    beh.name
                ));
            }
        }
        for (beh, ps) in t {
            if !BEHAVIOURS.iter().any(|x| x.name == beh) {
                return Err(format!("phrasings for unknown behaviour {beh}"));
            }
            for p in ps {
                if let Some(j) = seen.insert(p, i) {
                    return Err(format!("{p:?} is in sets {j} and {i}"));
                }
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_set_covers_every_behaviour_and_the_sets_are_disjoint() {
        check().unwrap();
        for b in BEHAVIOURS.iter() {
            assert_eq!(
                training_phrasings(b.name, PhraseSets::Base).len(),
                7,
                "{}",
                b.name
            );
            assert_eq!(
                training_phrasings(b.name, PhraseSets::Extra).len(),
                15,
                "{}",
                b.name
            );
            assert_eq!(
                training_phrasings(b.name, PhraseSets::More).len(),
                23,
                "{}",
                b.name
            );
            assert_eq!(
                &training_phrasings(b.name, PhraseSets::More)[..7],
                phrasings(b.name, Split::Train)
            );
        }
        assert_eq!(Split::parse("test"), Ok(Split::Test));
        assert_eq!(Split::parse("validation"), Ok(Split::Validation));
        assert!(Split::parse("held-out")
            .unwrap_err()
            .contains("expected train, development, validation or test"));
    }
}

#[cfg(test)]
mod file_tests {
    use super::*;

    /// The validation and test sets in the phrasing-file form (`data/phrases/
    /// validation_requests.toml`, `test_everyday.toml`, `test_requests.toml`,
    /// `test_spoken.toml`) read as phrasing files: every behaviour, at least four phrasings
    /// each, none of them in a built-in set or in another of these files.
    #[test]
    fn the_held_out_files_are_valid_phrasing_files_apart_from_every_other_set() {
        let b = book();
        let builtin: Vec<&str> = b
            .tiers
            .iter()
            .chain(b.held_out.iter())
            .flat_map(|t| t.values().flatten().copied())
            .collect();
        let mut seen: Vec<String> = Vec::new();
        let files = crate::phrase_files::VALIDATION_FILES
            .into_iter()
            .chain(crate::phrase_files::TEST_FILES);
        for (name, _) in files {
            let path = format!("{}/../../data/phrases/{name}", env!("CARGO_MANIFEST_DIR"));
            let set = PhrasingSet::parse(&path).unwrap();
            assert_eq!(set.behaviours().len(), BEHAVIOURS.len(), "{name}");
            for beh in BEHAVIOURS {
                let ps = set.phrasings(beh.name);
                assert!(ps.len() >= 4, "{name} {}: {ps:?}", beh.name);
                for p in ps {
                    assert!(
                        !builtin.iter().any(|q| q.eq_ignore_ascii_case(p)),
                        "{name}: {p:?} is in a built-in set"
                    );
                    assert!(
                        !seen.iter().any(|q| q.eq_ignore_ascii_case(p)),
                        "{name}: {p:?} is in another held-out file"
                    );
                    seen.push(p.to_string());
                }
            }
        }
        let bad = std::env::temp_dir().join(format!("daji-phr-{}.toml", std::process::id()));
        std::fs::write(&bad, "walk_forward = []\n").unwrap();
        assert!(PhrasingSet::parse(bad.to_str().unwrap())
            .unwrap_err()
            .contains("empty list"));
        std::fs::write(&bad, "fly = [\"up\"]\n").unwrap();
        assert!(PhrasingSet::parse(bad.to_str().unwrap())
            .unwrap_err()
            .contains("unknown behaviour \"fly\""));
        let _ = std::fs::remove_file(&bad);
        assert!(PhrasingSet::parse("no/such/file.toml")
            .unwrap_err()
            .contains("no such file"));
    }
}
