//! What the URDF parser does not keep: the line of every link and joint, whether a link has an
//! `<inertial>` at all, whether a joint has a `<limit>`, and the `holder:armature` extension.
//!
//! urdf-rs fills a missing `<inertial>` with a zero-mass default and drops unknown elements, so
//! these facts come from a second, position-aware read of the same text.

use std::collections::HashMap;

use crate::error::{ElementKind, Line, ModelError};

/// XML namespace of the project's URDF extensions (`xmlns:holder="..."` on `<robot>`).
pub const HOLDER_URDF_NAMESPACE: &str = "https://github.com/holder-robotics/holder/urdf";

/// Source facts about one `<link>`.
#[derive(Clone, Debug)]
pub(crate) struct RawLink {
    /// Line of the `<link>` tag.
    pub line: u32,
    /// Line of its `<inertial>`, if it has one.
    pub inertial_line: Option<u32>,
}

/// Source facts about one `<joint>`.
#[derive(Clone, Debug)]
pub(crate) struct RawJoint {
    /// Line of the `<joint>` tag.
    pub line: u32,
    /// Whether it has a `<limit>` child.
    pub has_limit: bool,
    /// The armature value from `<holder:armature value="..."/>`, kg m^2 (kg for prismatic).
    pub armature: Option<f64>,
}

/// Source facts about the whole file, keyed by element name.
#[derive(Clone, Debug, Default)]
pub(crate) struct RawDoc {
    pub links: HashMap<String, RawLink>,
    pub joints: HashMap<String, RawJoint>,
}

impl RawDoc {
    /// The line of a link, for error messages.
    pub fn link_line(&self, name: &str) -> Line {
        Line(self.links.get(name).map(|l| l.line))
    }

    /// The line of a link's inertial (or of the link when it has none), for error messages.
    pub fn inertial_line(&self, name: &str) -> Line {
        Line(
            self.links
                .get(name)
                .map(|l| l.inertial_line.unwrap_or(l.line)),
        )
    }

    /// The line of a joint, for error messages.
    pub fn joint_line(&self, name: &str) -> Line {
        Line(self.joints.get(name).map(|j| j.line))
    }
}

/// Reads the source facts; refuses text that is not well-formed XML, duplicate names and a
/// malformed armature extension.
pub(crate) fn scan(text: &str) -> Result<RawDoc, ModelError> {
    let doc = roxmltree::Document::parse(text).map_err(|e| ModelError::Xml {
        line: Line(Some(e.pos().row)),
        message: e.to_string(),
    })?;
    let line_of = |node: roxmltree::Node<'_, '_>| doc.text_pos_at(node.range().start).row;
    let mut raw = RawDoc::default();
    for node in doc.root_element().children().filter(|n| n.is_element()) {
        let tag = node.tag_name().name();
        if tag != "link" && tag != "joint" {
            continue;
        }
        let line = line_of(node);
        let Some(name) = node.attribute("name") else {
            return Err(ModelError::MissingElement {
                element: format!("a <{tag}>"),
                missing: "name attribute",
                line: Line(Some(line)),
            });
        };
        let missing = |missing| ModelError::MissingElement {
            element: format!("{tag} `{name}`"),
            missing,
            line: Line(Some(line)),
        };
        let child = |child: &str| {
            node.children()
                .find(|c| c.is_element() && c.tag_name().name() == child)
        };
        match tag {
            "link" => {
                if let Some(inertial) = child("inertial") {
                    let has = |what: &str| {
                        inertial
                            .children()
                            .any(|c| c.is_element() && c.tag_name().name() == what)
                    };
                    if !has("mass") {
                        return Err(missing("<mass> in its <inertial>"));
                    }
                    if !has("inertia") {
                        return Err(missing("<inertia> in its <inertial>"));
                    }
                }
                let inertial_line = child("inertial").map(line_of);
                let previous = raw.links.insert(
                    name.to_owned(),
                    RawLink {
                        line,
                        inertial_line,
                    },
                );
                if let Some(first) = previous {
                    return Err(duplicate(ElementKind::Link, name, line, first.line));
                }
            }
            "joint" => {
                if node.attribute("type").is_none() {
                    return Err(missing("type attribute"));
                }
                for (what, text) in [
                    ("parent", "<parent link=...>"),
                    ("child", "<child link=...>"),
                ] {
                    if child(what).and_then(|c| c.attribute("link")).is_none() {
                        return Err(missing(text));
                    }
                }
                let has_limit = node
                    .children()
                    .any(|c| c.is_element() && c.tag_name().name() == "limit");
                let armature = read_armature(node, name, &line_of)?;
                let previous = raw.joints.insert(
                    name.to_owned(),
                    RawJoint {
                        line,
                        has_limit,
                        armature,
                    },
                );
                if let Some(first) = previous {
                    return Err(duplicate(ElementKind::Joint, name, line, first.line));
                }
            }
            _ => {}
        }
    }
    Ok(raw)
}

fn duplicate(kind: ElementKind, name: &str, line: u32, first: u32) -> ModelError {
    ModelError::Duplicate {
        kind,
        name: name.to_owned(),
        line: Line(Some(line)),
        first,
    }
}

/// Reads `<holder:armature value="..."/>` of one joint: a finite, non-negative number, at most
/// once per joint.
fn read_armature(
    joint: roxmltree::Node<'_, '_>,
    name: &str,
    line_of: &dyn Fn(roxmltree::Node<'_, '_>) -> u32,
) -> Result<Option<f64>, ModelError> {
    let mut found = None;
    for node in joint.children().filter(|c| {
        c.is_element()
            && c.tag_name().name() == "armature"
            && c.tag_name().namespace() == Some(HOLDER_URDF_NAMESPACE)
    }) {
        let bad = |problem: String| ModelError::BadArmature {
            joint: name.to_owned(),
            problem,
            line: Line(Some(line_of(node))),
        };
        if found.is_some() {
            return Err(bad("given more than once".to_owned()));
        }
        let text = node
            .attribute("value")
            .ok_or_else(|| bad("no value attribute".to_owned()))?;
        let value: f64 = text
            .trim()
            .parse()
            .map_err(|_| bad(format!("`{text}` is not a number")))?;
        if !value.is_finite() || value < 0.0 {
            return Err(bad(format!(
                "{value} is not a finite, non-negative inertia"
            )));
        }
        found = Some(value);
    }
    Ok(found)
}
