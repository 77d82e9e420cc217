//! Datasets: deterministic sampling, pools of equilibria, direct and inverse fitting
//! labels, shards, and the provenance metadata every dataset file carries.
//!
//! One concern per module, each using only those listed before it: [`rng`] (the random
//! streams), [`shard`], [`pool`] (sampling and solving), [`labels`] (openings and their
//! labels), [`table`] (the schema, checks and content digest), [`metadata`] (provenance),
//! [`jobs`] (the chunked jobs both command lines and the Python package run), [`files`]
//! (atomic file placement) and [`parquet`] (the CLI's arrow reader and writer, feature
//! `cli`; the Python package writes the same schema with polars).

pub mod files;
pub mod jobs;
pub mod labels;
pub mod metadata;
#[cfg(any(feature = "cli", feature = "python"))]
pub mod parquet;
pub mod pool;
pub mod rng;
pub mod shard;
pub mod table;

pub use jobs::{inverse_job, openings_job, pool_job, Dataset};
pub use labels::{
    AuthorsSettings, Cursor, Distribution, InverseData, InverseMethod, OpeningsData,
    OpeningsSettings, Sampling,
};
pub use metadata::{parse_metadata, structure_from_json, structure_json};
pub use pool::{PoolData, PoolSettings};
pub use shard::Shard;
pub use table::{Column, Kind, Table, Values};

/// The version of the file layout and metadata described in `docs/dataset-schema.md`,
/// written by both writers.
pub const SCHEMA_VERSION: u64 = 3;
/// The versions both readers read: 3; 2 and 1, whose pools lack the `slack` column (derived
/// on read) and counted every converged and stable sample usable (`keep_slack` true); and
/// 1's pools' FNV-1a digest checked, its labels unchecked (version 1 labels carry no digest).
pub const READABLE_SCHEMA_VERSIONS: [u64; 3] = [1, 2, 3];
/// The Parquet key-value metadata key holding the provenance JSON.
pub const METADATA_KEY: &str = "tensegrity_rs";
