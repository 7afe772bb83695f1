//! Why a URDF was refused: one typed error per refusal, each naming the element and, where the
//! element can be found in the source text, its line.

use std::fmt;
use std::path::PathBuf;

/// A 1-based line number in the URDF source, when the element could be located.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Line(pub Option<u32>);

impl fmt::Display for Line {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            Some(line) => write!(f, " (line {line})"),
            None => Ok(()),
        }
    }
}

/// The two kinds of named URDF element.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ElementKind {
    /// A `<link>`.
    Link,
    /// A `<joint>`.
    Joint,
}

impl fmt::Display for ElementKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ElementKind::Link => "link",
            ElementKind::Joint => "joint",
        })
    }
}

/// A URDF that cannot become a serial chain with its tool frames.
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The file could not be read.
    #[error("cannot read URDF file {path}: {source}")]
    Io {
        /// The file that was asked for.
        path: PathBuf,
        /// The operating system's reason.
        source: std::io::Error,
    },
    /// The text is not well-formed XML.
    #[error("URDF is not well-formed XML{line}: {message}")]
    Xml {
        /// Where the parser stopped.
        line: Line,
        /// The XML parser's description.
        message: String,
    },
    /// The XML is well formed but the URDF parser refused it (a missing required element or a
    /// malformed number, for example).
    #[error("URDF parser refused the file: {message}")]
    Urdf {
        /// The URDF parser's description.
        message: String,
    },
    /// An element lacks a child element or attribute that URDF requires (a joint's `<parent>`,
    /// `<child>` or `type`, an inertial's `<mass>` or `<inertia>`, a link's or joint's name).
    #[error("{element}{line} has no {missing}")]
    MissingElement {
        /// The incomplete element, e.g. "joint `joint_2`".
        element: String,
        /// What it lacks, e.g. `"<child link=...>"`.
        missing: &'static str,
        /// The element's line.
        line: Line,
    },
    /// Two links or two joints share a name.
    #[error("{kind} `{name}`{line} is defined twice; the first definition is at line {first}")]
    Duplicate {
        /// Link or joint.
        kind: ElementKind,
        /// The shared name.
        name: String,
        /// The second definition.
        line: Line,
        /// Line of the first definition.
        first: u32,
    },
    /// A joint names a link that does not exist.
    #[error("joint `{joint}`{line} names {role} link `{link}`, which is not defined")]
    MissingLink {
        /// The joint that refers to the link.
        joint: String,
        /// "parent" or "child".
        role: &'static str,
        /// The missing link's name.
        link: String,
        /// The joint's line.
        line: Line,
    },
    /// A frame the loader was asked for (base, tool, sensor, flange, tip, view) is not a link.
    #[error("the {role} `{name}` is not a link of this URDF")]
    MissingFrame {
        /// Which option named it: "base link", "tool frame", "sensor frame", ...
        role: &'static str,
        /// The name that was asked for.
        name: String,
    },
    /// A link is the child of two joints, so the model is not a tree.
    #[error("link `{link}` has two parent joints, `{first}` and `{second}`{line}")]
    TwoParents {
        /// The link with two parents.
        link: String,
        /// The first joint naming it as child.
        first: String,
        /// The second joint naming it as child.
        second: String,
        /// The second joint's line.
        line: Line,
    },
    /// Following parents up from a link comes back to it.
    #[error("link `{link}`{line} is its own ancestor: the joints form a cycle")]
    Cycle {
        /// A link on the cycle.
        link: String,
        /// Its line.
        line: Line,
    },
    /// The tool frame does not hang below the base link.
    #[error("the tool frame `{tool}` is not below the base link `{base}`")]
    ToolNotBelowBase {
        /// The tool frame's name.
        tool: String,
        /// The base link's name.
        base: String,
    },
    /// A moving joint is not on the serial path from the base to the tool, so the chain cannot
    /// represent the link it moves.
    #[error(
        "joint `{joint}`{line} moves link `{link}`, which is off the serial path from the base to the tool"
    )]
    OffPath {
        /// The moving joint off the path.
        joint: String,
        /// The link it moves.
        link: String,
        /// The joint's line.
        line: Line,
    },
    /// A link is not connected to the base link at all.
    #[error("link `{link}`{line} is not connected to the base link")]
    Detached {
        /// The disconnected link.
        link: String,
        /// Its line.
        line: Line,
    },
    /// A joint type the serial chain cannot represent (floating, planar, spherical).
    #[error("joint `{joint}`{line} has type `{kind}`, which a serial chain does not support")]
    UnsupportedJointType {
        /// The joint.
        joint: String,
        /// Its declared type.
        kind: String,
        /// Its line.
        line: Line,
    },
    /// A moving joint's axis has zero (or non-finite) length.
    #[error("joint `{joint}`{line} has a zero axis")]
    ZeroAxis {
        /// The joint.
        joint: String,
        /// Its line.
        line: Line,
    },
    /// A joint's lower position limit lies above its upper one.
    #[error("joint `{joint}`{line} has lower limit {lower} above upper limit {upper}")]
    InvertedLimits {
        /// The joint.
        joint: String,
        /// Lower limit, rad or m.
        lower: f64,
        /// Upper limit, rad or m.
        upper: f64,
        /// Its line.
        line: Line,
    },
    /// A moving joint has no `<limit>`, or a speed or effort limit that is not positive.
    #[error("joint `{joint}`{line}: {problem}")]
    BadLimit {
        /// The joint.
        joint: String,
        /// What is wrong, in words.
        problem: String,
        /// Its line.
        line: Line,
    },
    /// A number that must be finite is infinite or NaN.
    #[error("{element}{line} contains a non-finite number in {field}")]
    NonFinite {
        /// The element, e.g. "joint `joint_2`" or "inertial of link `link_3`".
        element: String,
        /// Which value, e.g. "origin" or "mass".
        field: &'static str,
        /// The element's line.
        line: Line,
    },
    /// A link moved by a joint has no `<inertial>`.
    #[error("link `{link}`{line} is moved by a joint but has no <inertial>")]
    MissingInertial {
        /// The link.
        link: String,
        /// Its line.
        line: Line,
    },
    /// A link moved by a joint has a mass that is not positive, or any link has a negative mass.
    #[error(
        "link `{link}`{line} has mass {mass} kg; a moving link needs a positive mass and no link may have a negative one"
    )]
    NonPositiveMass {
        /// The link.
        link: String,
        /// The mass, kg.
        mass: f64,
        /// The inertial's line.
        line: Line,
    },
    /// A link's inertia tensor is not positive definite (positive semidefinite for a fixed link).
    #[error("link `{link}`{line} has an inertia tensor that is not positive definite")]
    NotPositiveDefinite {
        /// The link.
        link: String,
        /// The inertial's line.
        line: Line,
    },
    /// The `holder:armature` extension of a joint is malformed.
    #[error("joint `{joint}`{line} has a bad holder:armature: {problem}")]
    BadArmature {
        /// The joint.
        joint: String,
        /// What is wrong.
        problem: String,
        /// The armature element's line.
        line: Line,
    },
    /// The path from the base to the tool has a different number of moving joints than the
    /// caller's chain size.
    #[error(
        "the path from the base to the tool has {found} moving joints ({joints}), expected {expected}"
    )]
    JointCount {
        /// The N asked for.
        expected: usize,
        /// The number found.
        found: usize,
        /// The moving joints found, comma-separated.
        joints: String,
    },
    /// A tool frame hangs on a link other than the last moving link.
    #[error(
        "the {role} `{name}` is attached to link `{link}`, not to the last moving link `{last}`"
    )]
    FrameNotOnLastLink {
        /// Which frame: "sensor frame", "tool frame", ...
        role: &'static str,
        /// Its name.
        name: String,
        /// The chain link it is attached to.
        link: String,
        /// The last moving link.
        last: String,
    },
    /// The tool frame is not below the sensor frame, so the sensor would not carry the tool.
    #[error("the tool frame `{tool}` is not below the sensor frame `{sensor}`")]
    ToolNotBelowSensor {
        /// The tool frame.
        tool: String,
        /// The sensor frame.
        sensor: String,
    },
    /// The scope tip is not on the tool's z axis at or past the tool origin.
    #[error(
        "the tip frame `{tip}` is at ({x}, {y}, {z}) m in the tool frame; it must lie on the tool's +z axis"
    )]
    TipOffAxis {
        /// The tip frame.
        tip: String,
        /// Tip position in the tool frame, m.
        x: f64,
        /// Tip position in the tool frame, m.
        y: f64,
        /// Tip position in the tool frame, m.
        z: f64,
    },
    /// A load option is unusable.
    #[error("load option `{option}`: {problem}")]
    BadOption {
        /// The option's field name.
        option: &'static str,
        /// What is wrong.
        problem: String,
    },
}
