//! What an annotator style is ([`Annotator`]: its sentence shape, naming, habits and
//! tendencies) and the twenty styles ([`ANNOTATORS`], in id order); how a style phrases
//! a step is in [`super::annotators`].

use Naming::{Compound, PartOfObject, Possessive};
use Shape::{Descriptive, FirstPerson, GoalFirst, Imperative, Need, Polite, Sequential, Terse};

/// How sentences are built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shape {
    /// "Grasp the handle."
    Imperative,
    /// "Please grasp the handle." / "Could you grasp the handle?"
    Polite,
    /// "I grasp the handle." / "Now I will grasp the handle."
    FirstPerson,
    /// "The robot grasps the handle."
    Descriptive,
    /// "grasp handle"
    Terse,
    /// "First, ...", "Next, ...", "Finally, ..."
    Sequential,
    /// "To open the drawer, grasp the handle."
    GoalFirst,
    /// "You need to grasp the handle." / "The next step is to grasp the handle."
    Need,
}

/// How an object's part is named.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Naming {
    /// "the handle of the top drawer"
    PartOfObject,
    /// "the top drawer's handle"
    Possessive,
    /// "the top drawer handle"
    Compound,
}

/// One synthetic annotator.
#[derive(Clone, Debug, PartialEq)]
pub struct Annotator {
    pub id: &'static str,
    /// Mixed into the rng seed so annotators vary independently.
    pub salt: u64,
    pub shape: Shape,
    /// 0: action and object; 1: + gripper state; 2: + direction; 3: + distance.
    pub detail: u8,
    /// Which synonym the annotator prefers.
    pub vocabulary: usize,
    pub naming: Naming,
    /// Chains a grasp with the motion that ends at it ("move to X and grasp it").
    pub chains: bool,
    /// Tendencies, each a probability per reference: [pronoun for the object in hand,
    /// leave out the part or an adjective, spatial reference, adverb, careless slip].
    pub tendencies: [f64; 5],
    /// How often the favourite word is used rather than any synonym.
    pub loyalty: f64,
}

/// The annotators, in id order.
pub static ANNOTATORS: &[Annotator] = &[
    a(
        "synth-a01",
        Imperative,
        0,
        0,
        PartOfObject,
        false,
        [0.3, 0.2, 0.2, 0.1, 0.05],
        0.5,
    ),
    a(
        "synth-a02",
        Polite,
        1,
        1,
        Possessive,
        true,
        [0.5, 0.3, 0.1, 0.3, 0.02],
        0.4,
    ),
    a(
        "synth-a03",
        FirstPerson,
        2,
        2,
        Compound,
        false,
        [0.4, 0.4, 0.3, 0.1, 0.1],
        0.5,
    ),
    a(
        "synth-a04",
        Descriptive,
        1,
        3,
        PartOfObject,
        true,
        [0.2, 0.1, 0.4, 0.2, 0.03],
        0.6,
    ),
    a(
        "synth-a05",
        Terse,
        0,
        4,
        Compound,
        false,
        [0.6, 0.5, 0.1, 0.0, 0.15],
        0.6,
    ),
    a(
        "synth-a06",
        Sequential,
        2,
        5,
        Possessive,
        true,
        [0.5, 0.2, 0.3, 0.2, 0.05],
        0.4,
    ),
    a(
        "synth-a07",
        GoalFirst,
        1,
        6,
        PartOfObject,
        false,
        [0.3, 0.3, 0.2, 0.4, 0.04],
        0.5,
    ),
    a(
        "synth-a08",
        Imperative,
        3,
        7,
        Compound,
        true,
        [0.2, 0.1, 0.5, 0.1, 0.08],
        0.5,
    ),
    a(
        "synth-a09",
        Polite,
        2,
        8,
        PartOfObject,
        false,
        [0.4, 0.2, 0.2, 0.3, 0.03],
        0.4,
    ),
    a(
        "synth-a10",
        Descriptive,
        3,
        9,
        Possessive,
        false,
        [0.3, 0.2, 0.3, 0.2, 0.06],
        0.5,
    ),
    a(
        "synth-a11",
        FirstPerson,
        0,
        10,
        PartOfObject,
        true,
        [0.6, 0.4, 0.1, 0.2, 0.12],
        0.4,
    ),
    a(
        "synth-a12",
        Sequential,
        1,
        11,
        Compound,
        false,
        [0.3, 0.3, 0.2, 0.1, 0.05],
        0.5,
    ),
    a(
        "synth-a13",
        Need,
        1,
        12,
        PartOfObject,
        true,
        [0.4, 0.3, 0.3, 0.2, 0.05],
        0.4,
    ),
    a(
        "synth-a14",
        Imperative,
        2,
        13,
        Possessive,
        false,
        [0.5, 0.5, 0.2, 0.3, 0.2],
        0.3,
    ),
    a(
        "synth-a15",
        Terse,
        1,
        14,
        Compound,
        true,
        [0.7, 0.6, 0.2, 0.0, 0.1],
        0.5,
    ),
    a(
        "synth-a16",
        Need,
        0,
        15,
        Possessive,
        false,
        [0.3, 0.2, 0.4, 0.1, 0.04],
        0.6,
    ),
    a(
        "synth-a17",
        Polite,
        0,
        16,
        Compound,
        false,
        [0.5, 0.4, 0.2, 0.2, 0.08],
        0.5,
    ),
    a(
        "synth-a18",
        Descriptive,
        2,
        17,
        PartOfObject,
        true,
        [0.4, 0.2, 0.2, 0.3, 0.05],
        0.4,
    ),
    a(
        "synth-a19",
        GoalFirst,
        3,
        18,
        Possessive,
        false,
        [0.2, 0.1, 0.3, 0.2, 0.1],
        0.5,
    ),
    a(
        "synth-a20",
        Imperative,
        1,
        19,
        PartOfObject,
        false,
        [0.4, 0.3, 0.3, 0.4, 0.25],
        0.3,
    ),
];

#[allow(clippy::too_many_arguments)]
const fn a(
    id: &'static str,
    shape: Shape,
    detail: u8,
    vocabulary: usize,
    naming: Naming,
    chains: bool,
    tendencies: [f64; 5],
    loyalty: f64,
) -> Annotator {
    Annotator {
        id,
        salt: 0x9E37_79B9_0000_0000 ^ (vocabulary as u64 + 1).wrapping_mul(0x0100_0000_01B3),
        shape,
        detail,
        vocabulary,
        naming,
        chains,
        tendencies,
        loyalty,
    }
}
