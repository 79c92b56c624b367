//! The words the synthetic annotators choose from: synonyms for the objects, parts and
//! adjectives of the scenes, and, per action verb of the experts, the verb phrases that
//! say what the step does. Every phrase of a verb names its action (the test in
//! `sim/tests/references.rs` checks it against a word list of its own).

use crate::rng::Rng;

/// Ways to say a word of an object's or a part's name; the word itself comes first.
pub fn synonyms(word: &str) -> &'static [&'static str] {
    match word {
        // Object head nouns.
        "box" => &["box", "container", "case", "crate"],
        "laptop" => &["laptop", "notebook", "computer", "laptop computer"],
        "microwave" => &["microwave", "microwave oven", "oven"],
        "button" => &["button", "switch", "push button", "pushbutton"],
        "grill" => &["grill", "barbecue", "bbq grill", "barbecue grill"],
        "bottle" => &["bottle", "wine bottle"],
        "umbrella" => &["umbrella", "brolly"],
        "tap" => &["tap", "faucet", "tap handle"],
        "lamp" => &["lamp", "light", "desk lamp"],
        "cube" => &["cube", "block", "dice-shaped block"],
        "block" => &["block", "piece", "chunk"],
        "bar" => &["bar", "stick", "rod"],
        "brick" => &["brick", "block"],
        // Parts.
        "handle" => &["handle", "grip", "bar", "knob", "pull"],
        "lid" => &["lid", "cover", "top", "flap"],
        "cap" => &["cap", "top", "screw cap", "cork"],
        "screen" => &["screen", "lid", "display", "monitor"],
        "panel" => &["panel", "door", "sliding door"],
        "front" => &["front", "face", "front panel"],
        "canopy" => &["canopy", "top"],
        "switch" => &["switch", "button", "power switch", "toggle"],
        "gripper" => &["gripper", "hand", "claw", "robot hand"],
        "fingers" => &["fingers", "fingertips", "gripper fingers"],
        // Adjectives.
        "top" => &["top", "upper", "uppermost", "highest"],
        "bottom" => &["bottom", "lower", "lowest", "bottommost"],
        "middle" => &["middle", "centre", "central", "second"],
        "left" => &["left", "left-hand", "leftmost"],
        "right" => &["right", "right-hand", "rightmost"],
        "grey" => &["grey", "gray", "greyish"],
        "small" => &["small", "little", "tiny"],
        "large" => &["large", "big", "larger"],
        "wooden" => &["wooden", "wood", "brown wooden"],
        "chrome" => &["chrome", "silver", "metal"],
        "brass" => &["brass", "golden", "gold-coloured"],
        _ => &[],
    }
}

/// One of `options`: the annotator's favourite (`habit`) with probability `loyalty`,
/// otherwise any.
pub fn pick<'a>(options: &[&'a str], habit: usize, loyalty: f64, rng: &mut Rng) -> &'a str {
    if rng.unit() < loyalty {
        options[habit % options.len()]
    } else {
        options[rng.below_scaled(options.len())]
    }
}

/// A word of a name as the annotator says it.
pub fn say_word(word: &str, habit: usize, loyalty: f64, rng: &mut Rng) -> String {
    let options = synonyms(word);
    if options.is_empty() {
        word.to_string()
    } else {
        pick(options, habit, loyalty, rng).to_string()
    }
}

/// How a step's verb phrase is built: `{t}` is the target noun phrase (the part),
/// `{o}` the object's.
pub struct VerbPhrases {
    /// When the gripper closes during the step (grasp) or otherwise does what the verb
    /// says in one go.
    pub main: &'static [&'static str],
    /// A step of the same verb that follows another one of it (the second of five
    /// twists): "keep twisting", "turn it a bit more".
    pub again: &'static [&'static str],
}

/// The verb phrases of an expert verb. `moving_to_grasp` selects the phrases of the
/// step that brings the open fingers to a part they close on in the next step.
pub fn verb_phrases(verb: &str, moving_to_grasp: bool) -> VerbPhrases {
    let (main, again): (&[&str], &[&str]) = match verb {
        "approach" => (
            &[
                "move to {t}",
                "go over to {t}",
                "approach {t}",
                "reach toward {t}",
                "bring the gripper to {t}",
                "head for {t}",
                "position the gripper near {t}",
                "line the gripper up with {t}",
                "get close to {t}",
                "move the hand over to {t}",
                "come up to {t}",
                "hover near {t}",
            ],
            &[
                "move a little closer to {t}",
                "keep approaching {t}",
                "go nearer to {t}",
            ],
        ),
        "grasp" if moving_to_grasp => (
            &[
                "move to {t} to grasp it",
                "get into position to grab {t}",
                "bring the open fingers around {t} to grip it",
                "go to {t} ready to grasp it",
                "line up with {t} so you can grab it",
                "reach {t} for the grasp",
                "put the open gripper around {t} before grasping",
            ],
            &[
                "move the fingers onto {t} to grasp it",
                "get closer to {t} to grab it",
            ],
        ),
        "grasp" => (
            &[
                "grasp {t}",
                "grab {t}",
                "grip {t}",
                "take hold of {t}",
                "close the gripper on {t}",
                "clamp {t}",
                "seize {t}",
                "pinch {t}",
                "get a grip on {t}",
                "close the fingers around {t}",
                "catch hold of {t}",
                "grab onto {t}",
            ],
            &["grip {t} tighter", "close the fingers harder on {t}"],
        ),
        "pull" => (
            &[
                "pull {o}",
                "pull {o} out",
                "draw {o} out",
                "drag {o} back",
                "tug {o}",
                "pull {o} open",
                "slide {o} out",
                "pull on {o}",
                "yank {o} toward you",
                "open {o} by pulling",
            ],
            &[
                "keep pulling {o}",
                "pull {o} a bit further",
                "pull {o} the rest of the way",
            ],
        ),
        "push" => (
            &[
                "push {o}",
                "push {o} shut",
                "shove {o} closed",
                "press {o} closed",
                "slide {o} in",
                "push {o} in",
                "close {o} by pushing",
                "nudge {o} shut",
                "push {o} closed",
                "shut {o}",
            ],
            &[
                "keep pushing {o}",
                "push {o} the rest of the way",
                "push {o} a bit further",
            ],
        ),
        "press" => (
            &[
                "press {o}",
                "push down on {o}",
                "press down on {o}",
                "hit {o}",
                "tap {o}",
                "depress {o}",
                "push {o} down",
                "poke {o}",
                "press {o} firmly",
                "push {o}",
            ],
            &["press {o} again", "press down harder on {o}"],
        ),
        "turn" => (
            &[
                "turn {t}",
                "rotate {t}",
                "twist {t}",
                "swing {t} around",
                "turn {t} around",
                "rotate {t} sideways",
            ],
            &["keep turning {t}", "turn {t} a little more", "rotate {t} further"],
        ),
        "twist" => (
            &[
                "twist {t}",
                "twist {t} off",
                "turn {t}",
                "unscrew {t}",
                "rotate {t}",
                "screw {t} open",
                "twist {t} anticlockwise",
                "turn {t} counterclockwise",
            ],
            &[
                "keep twisting {t}",
                "turn {t} a bit more",
                "unscrew {t} further",
                "twist {t} again",
                "continue turning {t}",
                "rotate {t} some more",
            ],
        ),
        "slide" => (
            &[
                "slide {o} open",
                "slide {o} aside",
                "push {o} sideways",
                "slide {o} to the side",
                "shift {o} over",
                "slide {o} along",
                "slide {o} across",
            ],
            &["keep sliding {o}", "slide {o} further"],
        ),
        "lift" => (
            &[
                "lift {t}",
                "raise {t}",
                "pick up {t}",
                "lift {t} up",
                "pull {t} up",
                "hoist {t}",
                "take {t} up",
                "raise {t} off",
                "lift {t} away",
            ],
            &["lift {t} higher", "keep raising {t}", "raise {t} further"],
        ),
        "place" => (
            &[
                "put {t} down",
                "set {t} down",
                "place {t} on the table",
                "lower {t}",
                "put {t} on the table",
                "set {t} down on the table",
                "lower {t} onto the table",
            ],
            &["lower {t} a bit more", "put {t} down the rest of the way"],
        ),
        "retreat" => (
            &[
                "move back from {o}",
                "pull the gripper away from {o}",
                "back off from {o}",
                "withdraw from {o}",
                "move away from {o}",
                "retract the arm from {o}",
                "step back from {o}",
                "retreat from {o}",
                "take the hand away from {o}",
            ],
            &["move further away from {o}", "back away from {o} some more"],
        ),
        "reach" => (
            &[
                "touch {t}",
                "make contact with {t}",
                "put the fingers against {t}",
                "reach {t}",
                "rest the gripper against {t}",
                "place the gripper against {t}",
                "touch {t} with the fingertips",
                "bring the fingers up against {t}",
            ],
            &["press the fingers against {t}", "stay in contact with {t}"],
        ),
        "close" => (
            &[
                "close {t}",
                "shut {t}",
                "close the gripper",
                "bring the fingers together",
                "close the hand",
                "shut the gripper fingers",
                "close {t} completely",
            ],
            &["close {t} fully", "shut {t} tight"],
        ),
        "release" => (
            &[
                "release {t}",
                "let go of {t}",
                "open the gripper to release {t}",
                "drop {t}",
                "open the fingers and let go of {t}",
                "free {t}",
                "let {t} go",
                "release your grip on {t}",
            ],
            &["open the gripper wider", "let go of {t} completely"],
        ),
        _ => (&["{verb} {t}"], &["{verb} {t} again"]),
    };
    VerbPhrases { main, again }
}

/// A clause for a gripper change the verb does not already say.
pub fn gripper_clause(closes: bool) -> &'static [&'static str] {
    if closes {
        &[
            "with the fingers closed",
            "closing the gripper first",
            "after shutting the gripper",
            "with a closed hand",
        ]
    } else {
        &[
            "and then open the gripper",
            "and open the fingers",
            "and let go",
            "and release it",
        ]
    }
}

/// Adverbs a step's verb phrase may carry.
pub fn adverbs(verb: &str) -> &'static [&'static str] {
    match verb {
        "grasp" => &["firmly", "carefully", "gently", "securely"],
        "pull" | "push" | "slide" => &["slowly", "gently", "all the way", "steadily", "carefully"],
        "press" => &["firmly", "quickly", "once", "hard"],
        "turn" | "twist" => &["slowly", "carefully", "gently"],
        "lift" | "place" => &["carefully", "slowly", "gently", "smoothly"],
        _ => &["slowly", "carefully", "smoothly"],
    }
}

/// The text with its first letter upper-case.
pub fn capitalise(s: &str) -> String {
    let mut chars = s.chars();
    match chars.next() {
        Some(c) => c.to_uppercase().collect::<String>() + chars.as_str(),
        None => String::new(),
    }
}
