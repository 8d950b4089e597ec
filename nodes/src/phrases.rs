//! Natural-language phrasings of every teacher behaviour: the text half of DAJI-Flow's
//! text–intent pairs. Each behaviour has training phrasings and held-out ones that training
//! never sees; `daji eval flow` instructs the robot with the held-out ones.

use crate::teacher::BEHAVIOURS;

/// (behaviour, training phrasings, held-out phrasings).
pub const PHRASES: [(&str, &[&str], &[&str]); 14] = [
    (
        "stand",
        &[
            "stand still",
            "stand",
            "stay where you are",
            "hold still",
            "don't move",
            "a person stands still",
            "remain standing in place",
        ],
        &["just stand there", "keep still and wait"],
    ),
    (
        "walk_forward",
        &[
            "walk forward",
            "go straight ahead",
            "walk straight",
            "move forward",
            "a person walks forward",
            "step forward and keep walking",
            "walk ahead",
        ],
        &["head forward at a steady pace", "go forwards"],
    ),
    (
        "walk_backward",
        &[
            "walk backward",
            "walk backwards",
            "step back",
            "go backwards",
            "a person walks backward",
            "move back",
            "back up",
        ],
        &["reverse slowly", "retreat a few steps backwards"],
    ),
    (
        "turn_left",
        &[
            "turn left",
            "turn to the left",
            "rotate left",
            "spin left in place",
            "a person turns left",
            "face left",
            "turn counterclockwise",
        ],
        &["rotate to your left", "turn around to the left"],
    ),
    (
        "turn_right",
        &[
            "turn right",
            "turn to the right",
            "rotate right",
            "spin right in place",
            "a person turns right",
            "face right",
            "turn clockwise",
        ],
        &["rotate to your right", "turn around to the right"],
    ),
    (
        "sidestep_left",
        &[
            "sidestep left",
            "step to the left",
            "move sideways to the left",
            "shuffle left",
            "a person side steps to the left",
            "strafe left",
            "walk sideways left",
        ],
        &["slide over to the left", "take side steps to your left"],
    ),
    (
        "sidestep_right",
        &[
            "sidestep right",
            "step to the right",
            "move sideways to the right",
            "shuffle right",
            "a person side steps to the right",
            "strafe right",
            "walk sideways right",
        ],
        &["slide over to the right", "take side steps to your right"],
    ),
    (
        "walk_circle",
        &[
            "walk in a circle",
            "walk around in a circle",
            "go in circles",
            "circle around",
            "a person walks in a circle",
            "walk in a loop",
            "walk forward while turning left",
        ],
        &["make a circle while walking", "walk a round loop"],
    ),
    (
        "wave_right",
        &[
            "wave your right hand",
            "wave with the right hand",
            "wave right hand",
            "raise your right hand and wave",
            "a person waves with the right hand",
            "say hello with your right hand",
            "wave hello with the right arm",
        ],
        &[
            "greet someone with your right hand",
            "give a wave using the right arm",
        ],
    ),
    (
        "wave_left",
        &[
            "wave your left hand",
            "wave with the left hand",
            "wave left hand",
            "raise your left hand and wave",
            "a person waves with the left hand",
            "say hello with your left hand",
            "wave hello with the left arm",
        ],
        &[
            "greet someone with your left hand",
            "give a wave using the left arm",
        ],
    ),
    (
        "raise_arms",
        &[
            "raise both arms",
            "put your hands up",
            "lift your arms over your head",
            "raise your arms",
            "a person raises both arms",
            "arms up",
            "reach up high with both hands",
        ],
        &["hands in the air", "stretch both arms upwards"],
    ),
    (
        "clap",
        &[
            "clap your hands",
            "clap",
            "applaud",
            "clap hands together",
            "a person claps",
            "give a round of applause",
            "keep clapping",
        ],
        &["clap your hands in front of you", "start applauding"],
    ),
    (
        "t_pose",
        &[
            "t pose",
            "do a t pose",
            "spread your arms out to the sides",
            "hold your arms out sideways",
            "a person stands in a t pose",
            "arms out wide",
            "stretch your arms out horizontally",
        ],
        &[
            "make a t shape with your arms",
            "extend both arms to the side",
        ],
    ),
    (
        "walk_and_wave",
        &[
            "walk forward and wave",
            "wave while walking",
            "walk ahead waving your right hand",
            "walk and wave your hand",
            "a person walks forward while waving",
            "go forward and wave hello",
            "keep walking and waving",
        ],
        &[
            "wave your right hand as you walk forward",
            "stroll ahead while waving",
        ],
    ),
];

/// More training phrasings per behaviour (session 14), for `daji train flow --extra-phrasings`:
/// the held-out phrasings are the gap once the first seven are fitted. Written to avoid the
/// held-out phrasings' distinctive words (reverse, retreat, steady pace, turn around, slide
/// over, greet, in the air, applauding, t shape, stroll …), so the evaluation stays held out.
pub const EXTRA_PHRASES: [(&str, &[&str]); 14] = [
    (
        "stand",
        &[
            "stop",
            "stop moving",
            "freeze",
            "stay put",
            "halt",
            "stand in place",
            "remain motionless",
            "do nothing",
        ],
    ),
    (
        "walk_forward",
        &[
            "walk",
            "start walking",
            "keep walking forward",
            "move ahead",
            "proceed forward",
            "a person walks straight ahead",
            "take a walk forward",
            "march forward",
        ],
    ),
    (
        "walk_backward",
        &[
            "step backward",
            "move backwards",
            "walk back",
            "go back",
            "take a step back and keep going",
            "a person steps backward",
            "back away",
            "walk to the rear",
        ],
    ),
    (
        "turn_left",
        &[
            "turn left in place",
            "spin to the left",
            "pivot left",
            "rotate anticlockwise",
            "a person rotates to the left",
            "turn your body left",
            "face to the left",
            "yaw left",
        ],
    ),
    (
        "turn_right",
        &[
            "turn right in place",
            "spin to the right",
            "pivot right",
            "rotate to the right on the spot",
            "a person rotates to the right",
            "turn your body right",
            "face to the right",
            "yaw right",
        ],
    ),
    (
        "sidestep_left",
        &[
            "step sideways to the left",
            "side step left",
            "shift left",
            "move to the left sideways",
            "a person shuffles to the left",
            "crab walk left",
            "walk to the left side",
            "sidestep to the left",
        ],
    ),
    (
        "sidestep_right",
        &[
            "step sideways to the right",
            "side step right",
            "shift right",
            "move to the right sideways",
            "a person shuffles to the right",
            "crab walk right",
            "walk to the right side",
            "sidestep to the right",
        ],
    ),
    (
        "walk_circle",
        &[
            "walk in circles",
            "go around in a circle",
            "walk a circle",
            "a person circles around",
            "walk around in a ring",
            "walk laps in a circle",
            "keep turning while walking",
            "walk in a curve",
        ],
    ),
    (
        "wave_right",
        &[
            "wave the right hand",
            "right hand wave",
            "wave hi with your right hand",
            "wave goodbye with the right hand",
            "lift your right hand and wave it",
            "a person waves the right arm",
            "wave the right arm",
            "wave right",
        ],
    ),
    (
        "wave_left",
        &[
            "wave the left hand",
            "left hand wave",
            "wave hi with your left hand",
            "wave goodbye with the left hand",
            "lift your left hand and wave it",
            "a person waves the left arm",
            "wave the left arm",
            "wave left",
        ],
    ),
    (
        "raise_arms",
        &[
            "raise both hands",
            "lift both arms",
            "hands up",
            "put both arms up",
            "raise your hands above your head",
            "a person lifts both arms",
            "arms above your head",
            "reach for the sky",
        ],
    ),
    (
        "clap",
        &[
            "clap your hands together",
            "clapping",
            "give a clap",
            "a person claps their hands",
            "clap loudly",
            "applaud with your hands",
            "clap along",
            "show applause",
        ],
    ),
    (
        "t_pose",
        &[
            "t-pose",
            "stand in a t pose",
            "arms straight out to the sides",
            "hold a t pose",
            "a person holds a t pose",
            "spread both arms wide",
            "put your arms out horizontally",
            "strike a t pose",
        ],
    ),
    (
        "walk_and_wave",
        &[
            "walk while waving",
            "walk and wave",
            "wave as you walk",
            "keep waving while walking forward",
            "walk forward waving hello",
            "a person waves while walking",
            "go ahead and wave while moving",
            "walk along waving",
        ],
    ),
];

/// A third set of training phrasings per behaviour (session 18), for `daji train flow
/// --more-phrasings` (with [`EXTRA_PHRASES`]: 23 per behaviour). Written like the extra ones,
/// avoiding the held-out phrasings' distinctive words; they add contrasts the first 15 lack
/// (the same direction words with another verb: "step left" / "turn left"), adverbs
/// ("carefully", "calmly") and other sentence shapes. Note for the evaluation: written after
/// the held-out results of sessions 14–17 were known.
pub const MORE_PHRASES: [(&str, &[&str]); 14] = [
    (
        "stand",
        &[
            "stay still",
            "be still",
            "remain still",
            "stand perfectly still",
            "stop walking",
            "a person is standing",
            "stand upright calmly",
            "stay in place",
        ],
    ),
    (
        "walk_forward",
        &[
            "advance",
            "walk straight on",
            "move to the front",
            "keep moving forward",
            "a person is walking forward",
            "continue straight ahead",
            "take steps forward carefully",
            "walk onward",
        ],
    ),
    (
        "walk_backward",
        &[
            "backpedal",
            "move backward",
            "step backwards",
            "a person is walking backward",
            "take steps backward",
            "back off",
            "walk backward carefully",
            "move away backward",
        ],
    ),
    (
        "turn_left",
        &[
            "turn towards the left",
            "rotate counterclockwise",
            "spin counterclockwise",
            "a person is turning left",
            "pivot to the left",
            "turn left on the spot",
            "keep turning left",
            "turn leftwards calmly",
        ],
    ),
    (
        "turn_right",
        &[
            "turn towards the right",
            "rotate clockwise",
            "spin clockwise",
            "a person is turning right",
            "pivot to the right",
            "turn right on the spot",
            "keep turning right",
            "turn rightwards calmly",
        ],
    ),
    (
        "sidestep_left",
        &[
            "strafe to the left",
            "shuffle to the left",
            "move left without turning",
            "step left",
            "side-step left",
            "a person is sidestepping left",
            "walk sideways to the left",
            "go sideways left carefully",
        ],
    ),
    (
        "sidestep_right",
        &[
            "strafe to the right",
            "shuffle to the right",
            "move right without turning",
            "step right",
            "side-step right",
            "a person is sidestepping right",
            "walk sideways to the right",
            "go sideways right carefully",
        ],
    ),
    (
        "walk_circle",
        &[
            "walk in a big circle",
            "circle",
            "walk along a circular path",
            "a person is walking in circles",
            "do a lap",
            "walk around in circles",
            "walk and turn left at the same time",
            "follow a circular path calmly",
        ],
    ),
    (
        "wave_right",
        &[
            "wave to me with your right hand",
            "right hand hello",
            "wave your right arm",
            "a person is waving the right hand",
            "wave with your right arm",
            "lift the right arm and wave",
            "wave hello, right hand",
            "stand and wave the right hand",
        ],
    ),
    (
        "wave_left",
        &[
            "wave to me with your left hand",
            "left hand hello",
            "wave your left arm",
            "a person is waving the left hand",
            "wave with your left arm",
            "lift the left arm and wave",
            "wave hello, left hand",
            "stand and wave the left hand",
        ],
    ),
    (
        "raise_arms",
        &[
            "lift your hands up high",
            "both arms up",
            "hold both arms up",
            "put your arms up high",
            "a person is raising both arms",
            "raise your arms overhead",
            "arms overhead",
            "lift both hands overhead calmly",
        ],
    ),
    (
        "clap",
        &[
            "clap repeatedly",
            "clap your hands repeatedly",
            "a person is clapping",
            "clap for me",
            "put your hands together",
            "hand clapping",
            "clap with both hands",
            "keep clapping your hands",
        ],
    ),
    (
        "t_pose",
        &[
            "arms out sideways",
            "hold both arms out level",
            "a person is in a t pose",
            "open your arms wide",
            "raise your arms to shoulder height",
            "hold your arms out straight",
            "spread your arms",
            "lift your arms out sideways to shoulder level",
        ],
    ),
    (
        "walk_and_wave",
        &[
            "walk forward while waving your hand",
            "wave hello and keep walking",
            "march ahead and wave",
            "a person is walking and waving",
            "walk and wave at the same time",
            "walk forward, waving",
            "move forward while waving hello",
            "wave while you move ahead",
        ],
    ),
];

/// A second held-out set (session 18), written before any model was measured on it and
/// used to choose nothing: by session 18 the first held-out set had steered five sessions of
/// choices (which fine-tune to ship, which phrasings to add), so it no longer measures
/// generalisation cleanly. `daji eval --phrasings fresh`.
pub const FRESH_PHRASES: [(&str, &[&str]); 14] = [
    (
        "stand",
        &["stand still for a moment", "wait here without moving"],
    ),
    ("walk_forward", &["go straight", "start moving forward"]),
    (
        "walk_backward",
        &["walk in reverse", "take a few steps back"],
    ),
    ("turn_left", &["turn to your left", "do a left turn"]),
    ("turn_right", &["turn to your right", "do a right turn"]),
    (
        "sidestep_left",
        &["move left with side steps", "side shuffle to the left"],
    ),
    (
        "sidestep_right",
        &["move right with side steps", "side shuffle to the right"],
    ),
    (
        "walk_circle",
        &["walk around a circle", "go round in a circle"],
    ),
    (
        "wave_right",
        &[
            "wave at me with your right hand",
            "wave hello using your right hand",
        ],
    ),
    (
        "wave_left",
        &[
            "wave at me with your left hand",
            "wave hello using your left hand",
        ],
    ),
    ("raise_arms", &["lift your arms up", "throw your hands up"]),
    (
        "clap",
        &["clap your hands a few times", "give some applause"],
    ),
    (
        "t_pose",
        &["hold your arms straight out to your sides", "do the t pose"],
    ),
    (
        "walk_and_wave",
        &["walk ahead and wave hello", "wave while you walk forward"],
    ),
];

/// A validation set (session 19), written before any model was run on it: the phrasings that
/// choices between training runs are made on (`daji train probe --phrasings val`, `daji eval
/// --phrasings val`), so that the held-out and fresh sets only report. Training never sees it.
pub const VAL_PHRASES: [(&str, &[&str]); 14] = [
    ("stand", &["don't go anywhere", "stop and stay there"]),
    ("walk_forward", &["advance ahead", "walk toward the front"]),
    ("walk_backward", &["head backwards", "walk back slowly"]),
    (
        "turn_left",
        &["swivel to your left", "swing around to your left"],
    ),
    (
        "turn_right",
        &["swivel to your right", "swing around to your right"],
    ),
    (
        "sidestep_left",
        &["shift sideways to the left", "slide sideways leftwards"],
    ),
    (
        "sidestep_right",
        &["shift sideways to the right", "slide sideways rightwards"],
    ),
    (
        "walk_circle",
        &["walk round and round", "circle around while walking"],
    ),
    (
        "wave_right",
        &[
            "give me a wave with your right hand",
            "wave your right arm at me",
        ],
    ),
    (
        "wave_left",
        &[
            "give me a wave with your left hand",
            "wave your left arm at me",
        ],
    ),
    (
        "raise_arms",
        &["arms up over your head", "reach for the sky with both arms"],
    ),
    (
        "clap",
        &[
            "bring your palms together repeatedly",
            "clap like an audience",
        ],
    ),
    (
        "t_pose",
        &[
            "spread your arms out wide",
            "make a letter t with your body",
        ],
    ),
    (
        "walk_and_wave",
        &["keep waving as you move ahead", "walk on while waving"],
    ),
];

/// Which phrasings: those training uses, those it never sees, the second never-seen set, or
/// the never-seen set that runs are chosen on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Split {
    Train,
    HeldOut,
    Fresh,
    Val,
}

impl Split {
    /// From a command line's `--phrasings` value (clap's parser for it, which names the flag).
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "train" => Ok(Self::Train),
            "held-out" => Ok(Self::HeldOut),
            "fresh" => Ok(Self::Fresh),
            "val" => Ok(Self::Val),
            p => Err(format!("{p:?}: expected train, held-out, fresh or val")),
        }
    }

    /// How reports name it.
    pub fn label(self) -> &'static str {
        match self {
            Self::Train => "training",
            Self::HeldOut => "held-out",
            Self::Fresh => "fresh held-out",
            Self::Val => "validation",
        }
    }
}

/// `behaviour`'s row of a (behaviour, phrasings) table (empty for an unknown behaviour).
fn row(table: &[(&str, &'static [&'static str])], behaviour: &str) -> &'static [&'static str] {
    table
        .iter()
        .find(|(b, _)| *b == behaviour)
        .map_or(&[], |(_, p)| p)
}

/// The phrasings of `behaviour` in `split` (empty for an unknown behaviour).
pub fn phrasings(behaviour: &str, split: Split) -> &'static [&'static str] {
    let main = PHRASES.iter().find(|(b, _, _)| *b == behaviour);
    match split {
        Split::Train => main.map_or(&[], |(_, t, _)| t),
        Split::HeldOut => main.map_or(&[], |(_, _, h)| h),
        Split::Fresh => row(&FRESH_PHRASES, behaviour),
        Split::Val => row(&VAL_PHRASES, behaviour),
    }
}

/// How many of the training phrasing sets training samples from: the first 7 per behaviour,
/// plus [`EXTRA_PHRASES`]' (15), plus [`MORE_PHRASES`]' (23).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PhraseSets {
    Base,
    Extra,
    More,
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
}

/// The phrasings training samples for `behaviour` from `sets`.
pub fn training_phrasings(behaviour: &str, sets: PhraseSets) -> Vec<&'static str> {
    let mut p = phrasings(behaviour, Split::Train).to_vec();
    if sets != PhraseSets::Base {
        p.extend_from_slice(row(&EXTRA_PHRASES, behaviour));
    }
    if sets == PhraseSets::More {
        p.extend_from_slice(row(&MORE_PHRASES, behaviour));
    }
    p
}

/// Every behaviour has phrasings and the table names no behaviour the teacher lacks.
pub fn check() -> Result<(), String> {
    for b in BEHAVIOURS.iter() {
        if phrasings(b.name, Split::Train).is_empty()
            || phrasings(b.name, Split::HeldOut).is_empty()
            || phrasings(b.name, Split::Fresh).is_empty()
            || phrasings(b.name, Split::Val).is_empty()
        {
            return Err(format!("behaviour {} has no phrasings", b.name));
        }
    }
    for b in PHRASES
        .iter()
        .map(|(b, _, _)| b)
        .chain(EXTRA_PHRASES.iter().map(|(b, _)| b))
        .chain(MORE_PHRASES.iter().map(|(b, _)| b))
        .chain(FRESH_PHRASES.iter().map(|(b, _)| b))
        .chain(VAL_PHRASES.iter().map(|(b, _)| b))
    {
        if !BEHAVIOURS.iter().any(|x| x.name == *b) {
            return Err(format!("phrasings for unknown behaviour {b}"));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_behaviour_has_disjoint_train_held_out_fresh_and_val_phrasings() {
        check().unwrap();
        let mut all: Vec<&str> = Vec::new();
        for (_, t, h) in PHRASES.iter() {
            all.extend(t.iter().chain(h.iter()));
        }
        for (b, e) in EXTRA_PHRASES.iter() {
            assert_eq!(training_phrasings(b, PhraseSets::Extra).len(), 15, "{b}");
            all.extend(e.iter());
        }
        for (b, e) in MORE_PHRASES.iter() {
            assert_eq!(training_phrasings(b, PhraseSets::More).len(), 23, "{b}");
            assert_eq!(training_phrasings(b, PhraseSets::Base).len(), 7, "{b}");
            all.extend(e.iter());
        }
        for (_, f) in FRESH_PHRASES.iter().chain(VAL_PHRASES.iter()) {
            all.extend(f.iter());
        }
        let n = all.len();
        all.sort();
        all.dedup();
        assert_eq!(all.len(), n, "a phrasing appears twice");
        assert_eq!(Split::parse("fresh"), Ok(Split::Fresh));
        assert_eq!(Split::parse("val"), Ok(Split::Val));
        assert!(Split::parse("test")
            .unwrap_err()
            .contains("expected train, held-out, fresh or val"));
    }
}
