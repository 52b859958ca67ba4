//! The protobuf schemas a recording embeds: for each recorded message, the part of
//! `proto/`'s descriptor set that decodes it (the messages and enums it reaches, no
//! services, no source comments). A file holds each schema twice (where its channel opens
//! and in the summary), and a short session's file would otherwise be mostly schema.

use crate::service::proto::FILE_DESCRIPTOR_SET;
use prost::Message;
use prost_types::{DescriptorProto, FileDescriptorSet};
use std::collections::BTreeSet;
use std::sync::OnceLock;

/// A recorded protobuf message: its full name and the schema that decodes it.
pub(super) struct Schema {
    /// Package and name, `rowguard.v1.Frame`.
    pub name: &'static str,
    /// The cut descriptor set.
    pub data: Vec<u8>,
}

/// The schemas of the frame, decision and step channels.
pub(super) struct Schemas {
    /// `rowguard.v1.Frame`.
    pub frame: Schema,
    /// `rowguard.v1.Decision`.
    pub decision: Schema,
    /// `rowguard.v1.RecordedStep`.
    pub step: Schema,
}

/// The recorded messages' schemas, cut once per process.
pub(super) fn schemas() -> &'static Schemas {
    static SCHEMAS: OnceLock<Schemas> = OnceLock::new();
    SCHEMAS.get_or_init(|| {
        let cut = |name| Schema {
            name,
            data: schema_for(FILE_DESCRIPTOR_SET, name),
        };
        Schemas {
            frame: cut("rowguard.v1.Frame"),
            decision: cut("rowguard.v1.Decision"),
            step: cut("rowguard.v1.RecordedStep"),
        }
    })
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
    let top = defined(set);
    let messages: Vec<(String, &DescriptorProto)> = set
        .file
        .iter()
        .flat_map(|f| {
            let package = f.package();
            f.message_type
                .iter()
                .map(move |m| (format!(".{package}.{}", m.name()), m))
        })
        .collect();
    let owner = |type_name: &str| owner(&top, type_name).cloned();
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

/// The top-level messages and enums `set` defines, as `.package.Name`.
fn defined(set: &FileDescriptorSet) -> BTreeSet<String> {
    let mut names = BTreeSet::new();
    for file in &set.file {
        let package = file.package();
        names.extend(
            file.message_type
                .iter()
                .map(|m| format!(".{package}.{}", m.name())),
        );
        names.extend(
            file.enum_type
                .iter()
                .map(|e| format!(".{package}.{}", e.name())),
        );
    }
    names
}

/// The name in `top` that defines `type_name`: itself, or for a nested type
/// `.p.Outer.Inner` the top-level `.p.Outer` that holds it.
fn owner<'a>(top: &'a BTreeSet<String>, type_name: &str) -> Option<&'a String> {
    top.iter()
        .filter(|t| {
            type_name
                .strip_prefix(t.as_str())
                .is_some_and(|rest| rest.is_empty() || rest.starts_with('.'))
        })
        .max_by_key(|t| t.len())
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
        let top = defined(set);
        for m in set.file.iter().flat_map(|f| &f.message_type) {
            let mut types = Vec::new();
            field_types(m, &mut types);
            for t in types {
                assert!(
                    owner(&top, t).is_some(),
                    "{} refers to {t}, which the cut set lacks",
                    m.name()
                );
            }
        }
    }

    #[test]
    fn each_schema_holds_its_message_and_what_it_reaches_and_nothing_else() {
        let full = decoded(FILE_DESCRIPTOR_SET);
        let all = schemas();
        for (schema, root, absent) in [
            (&all.frame, "Frame", "Decision"),
            (&all.decision, "Decision", "Frame"),
            (&all.step, "RecordedStep", "Decision"),
        ] {
            assert_eq!(schema.name, format!("rowguard.v1.{root}"));
            let bytes = schema.data.as_slice();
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
