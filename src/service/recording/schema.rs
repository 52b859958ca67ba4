//! The protobuf schemas a recording embeds: for each recorded message, the part of
//! `proto/`'s descriptor set that decodes it (the messages and enums it reaches, no
//! services, no source comments). A file holds each schema twice (where its channel opens
//! and in the summary), and a short session's file would otherwise be mostly schema.

use crate::service::proto::FILE_DESCRIPTOR_SET;
use prost::Message;
use prost_types::{DescriptorProto, FileDescriptorSet};
use std::collections::BTreeSet;
use std::sync::OnceLock;

/// The schema of the frame channel, `rowguard.v1.Frame`.
pub(super) fn frame_schema() -> &'static [u8] {
    static SCHEMA: OnceLock<Vec<u8>> = OnceLock::new();
    SCHEMA.get_or_init(|| schema_for(FILE_DESCRIPTOR_SET, "rowguard.v1.Frame"))
}

/// The schema of the decision channel, `rowguard.v1.Decision`.
pub(super) fn decision_schema() -> &'static [u8] {
    static SCHEMA: OnceLock<Vec<u8>> = OnceLock::new();
    SCHEMA.get_or_init(|| schema_for(FILE_DESCRIPTOR_SET, "rowguard.v1.Decision"))
}

/// The schema of the step channel, `rowguard.v1.RecordedStep`.
pub(super) fn step_schema() -> &'static [u8] {
    static SCHEMA: OnceLock<Vec<u8>> = OnceLock::new();
    SCHEMA.get_or_init(|| schema_for(FILE_DESCRIPTOR_SET, "rowguard.v1.RecordedStep"))
}

/// The encoded descriptor set `set` cut down to what decodes the message `full_name`
/// (package and name, no leading dot); `set` whole when it does not decode.
fn schema_for(set: &[u8], full_name: &str) -> Vec<u8> {
    let Ok(mut set) = FileDescriptorSet::decode(set) else {
        return set.to_vec();
    };
    let kept = reachable(&set, &format!(".{full_name}"));
    for file in &mut set.file {
        let package = file.package().to_string();
        let name = |n: &str| format!(".{package}.{n}");
        file.message_type.retain(|m| kept.contains(&name(m.name())));
        file.enum_type.retain(|e| kept.contains(&name(e.name())));
        file.service.clear();
        file.source_code_info = None;
    }
    set.encode_to_vec()
}

/// The top-level messages and enums of `set` (as `.package.Name`) that `root` reaches
/// through its fields, its nested messages' fields included, `root` among them.
fn reachable(set: &FileDescriptorSet, root: &str) -> BTreeSet<String> {
    let mut messages = Vec::new();
    let mut top = BTreeSet::new();
    for file in &set.file {
        let package = file.package();
        for m in &file.message_type {
            let name = format!(".{package}.{}", m.name());
            top.insert(name.clone());
            messages.push((name, m));
        }
        for e in &file.enum_type {
            top.insert(format!(".{package}.{}", e.name()));
        }
    }
    // A nested type `.p.Outer.Inner` is kept by keeping `.p.Outer`.
    let owner = |type_name: &str| {
        top.iter()
            .filter(|t| type_name == t.as_str() || type_name.starts_with(&format!("{t}.")))
            .max_by_key(|t| t.len())
            .cloned()
    };
    let mut kept = BTreeSet::new();
    let mut pending: Vec<String> = owner(root).into_iter().collect();
    while let Some(name) = pending.pop() {
        if !kept.insert(name.clone()) {
            continue;
        }
        if let Some((_, m)) = messages.iter().find(|(n, _)| *n == name) {
            let mut referenced = Vec::new();
            field_types(m, &mut referenced);
            pending.extend(referenced.iter().filter_map(|t| owner(t)));
        }
    }
    kept
}

/// Every type name the fields of `message` and of its nested messages refer to.
fn field_types<'a>(message: &'a DescriptorProto, out: &mut Vec<&'a str>) {
    out.extend(
        message
            .field
            .iter()
            .map(|f| f.type_name())
            .filter(|t| !t.is_empty()),
    );
    for nested in &message.nested_type {
        field_types(nested, out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decoded(bytes: &[u8]) -> FileDescriptorSet {
        FileDescriptorSet::decode(bytes).unwrap()
    }

    /// Every name a message of the cut set refers to is defined in it, so that a reader
    /// builds its decoder from it alone.
    fn closed(set: &FileDescriptorSet) {
        let mut defined = Vec::new();
        for file in &set.file {
            let package = file.package();
            defined.extend(
                file.message_type
                    .iter()
                    .map(|m| format!(".{package}.{}", m.name())),
            );
            defined.extend(
                file.enum_type
                    .iter()
                    .map(|e| format!(".{package}.{}", e.name())),
            );
        }
        for m in set.file.iter().flat_map(|f| &f.message_type) {
            let mut types = Vec::new();
            field_types(m, &mut types);
            for t in types {
                assert!(
                    defined
                        .iter()
                        .any(|k| t == k.as_str() || t.starts_with(&format!("{k}."))),
                    "{} refers to {t}, which the cut set lacks",
                    m.name()
                );
            }
        }
    }

    #[test]
    fn each_schema_holds_its_message_and_what_it_reaches_and_nothing_else() {
        let full = decoded(FILE_DESCRIPTOR_SET);
        for (bytes, root, absent) in [
            (frame_schema(), "Frame", "Decision"),
            (decision_schema(), "Decision", "Frame"),
            (step_schema(), "RecordedStep", "Decision"),
        ] {
            let set = decoded(bytes);
            closed(&set);
            let names: Vec<&str> = set.file[0].message_type.iter().map(|m| m.name()).collect();
            assert!(names.contains(&root), "{root} missing from {names:?}");
            assert!(!names.contains(&absent), "{absent} kept in {root}'s schema");
            assert!(set.file.iter().all(|f| f.service.is_empty()));
            assert!(
                names.len() < full.file[0].message_type.len(),
                "{root}: nothing cut"
            );
            assert!(
                bytes.len() < FILE_DESCRIPTOR_SET.len() / 3,
                "{root}: {}",
                bytes.len()
            );
        }
    }

    #[test]
    fn a_set_that_does_not_decode_is_kept_whole() {
        let junk = [0xff_u8, 0xff, 0xff];
        assert_eq!(schema_for(&junk, "rowguard.v1.Frame"), junk.to_vec());
    }
}
