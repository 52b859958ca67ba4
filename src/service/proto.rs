//! The generated gRPC types and stubs of `proto/rowguard/v1`.
#![allow(missing_docs, clippy::all, clippy::pedantic)]

tonic::include_proto!("rowguard.v1");

/// The encoded descriptor set of `proto/`, served by gRPC reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("rowguard_descriptor");
