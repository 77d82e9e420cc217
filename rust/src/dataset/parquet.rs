//! Parquet files of the CLI (arrow writer): the schema of `docs/dataset-schema.md`.
//!
//! Writes are atomic: the table goes to a temporary file in the destination's directory,
//! which is renamed over the destination only once complete; on any error it is removed.

use super::{parse_metadata, InverseData, OpeningsData, PoolData, METADATA_KEY};
use crate::error::{InputError, Result};
use crate::structure::Structure;
use arrow_array::{
    Array, ArrayRef, BooleanArray, FixedSizeListArray, Float64Array, RecordBatch, StringArray,
    UInt32Array, UInt64Array,
};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use serde_json::Value;
use std::fs::File;
use std::path::Path;
use std::sync::Arc;

fn io_error(argument: &str, path: &Path, what: &str, e: impl std::fmt::Display) -> InputError {
    InputError::new(argument, format!("{}: {what} ({e})", path.display()))
}

/// Checks that `path` can be written: its directory exists and, unless `overwrite`, the
/// file does not. Call it before long work so that a bad destination fails fast.
pub fn check_destination(argument: &str, path: &Path, overwrite: bool) -> Result<()> {
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if !parent.is_dir() {
        return Err(InputError::new(
            argument,
            format!(
                "{}: the directory {} does not exist",
                path.display(),
                parent.display()
            ),
        ));
    }
    if path.is_dir() {
        return Err(InputError::new(
            argument,
            format!("{} is a directory", path.display()),
        ));
    }
    if path.exists() && !overwrite {
        return Err(InputError::new(
            argument,
            format!(
                "{} exists; pass --force (overwrite=True) to replace it",
                path.display()
            ),
        ));
    }
    Ok(())
}

fn list_array(values: &[f64], size: usize) -> ArrayRef {
    Arc::new(FixedSizeListArray::new(
        Arc::new(Field::new("item", DataType::Float64, true)),
        size as i32,
        Arc::new(Float64Array::from(values.to_vec())),
        None,
    ))
}

fn write_atomic(
    argument: &str,
    path: &Path,
    overwrite: bool,
    columns: Vec<(&str, bool, ArrayRef)>,
    metadata: &Value,
) -> Result<()> {
    check_destination(argument, path, overwrite)?;
    let schema = Arc::new(Schema::new(
        columns
            .iter()
            .map(|(name, nullable, a)| Field::new(*name, a.data_type().clone(), *nullable))
            .collect::<Vec<_>>(),
    ));
    let batch = RecordBatch::try_new(schema.clone(), columns.into_iter().map(|c| c.2).collect())
        .map_err(|e| io_error(argument, path, "could not assemble the table", e))?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
    let props = WriterProperties::builder()
        .set_compression(Compression::SNAPPY)
        .set_key_value_metadata(Some(vec![KeyValue::new(
            METADATA_KEY.to_string(),
            metadata.to_string(),
        )]))
        .build();
    let result = (|| {
        let file = File::create(&tmp).map_err(|e| io_error(argument, path, "cannot create", e))?;
        let mut writer = ArrowWriter::try_new(file, schema, Some(props))
            .map_err(|e| io_error(argument, path, "cannot write", e))?;
        writer
            .write(&batch)
            .map_err(|e| io_error(argument, path, "cannot write", e))?;
        let file = writer
            .into_inner()
            .map_err(|e| io_error(argument, path, "cannot write", e))?;
        file.sync_all()
            .map_err(|e| io_error(argument, path, "cannot write", e))?;
        std::fs::rename(&tmp, path).map_err(|e| io_error(argument, path, "cannot rename", e))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Writes a pool file; `metadata` from [`super::pool_metadata`].
pub fn write_pool(
    path: &Path,
    pool: &PoolData,
    structure: &Structure,
    metadata: &Value,
    overwrite: bool,
) -> Result<()> {
    pool.check(structure)?;
    let columns: Vec<(&str, bool, ArrayRef)> = vec![
        (
            "sample_id",
            false,
            Arc::new(UInt64Array::from(pool.sample_id.clone())),
        ),
        (
            "rest_lengths",
            false,
            list_array(&pool.rest_lengths, structure.num_members()),
        ),
        (
            "positions",
            false,
            list_array(&pool.positions, structure.dof()),
        ),
        (
            "converged",
            false,
            Arc::new(BooleanArray::from(pool.converged.clone())),
        ),
        (
            "stable",
            false,
            Arc::new(BooleanArray::from(pool.stable.clone())),
        ),
        (
            "iterations",
            false,
            Arc::new(UInt32Array::from(pool.iterations.clone())),
        ),
        (
            "residual",
            false,
            Arc::new(Float64Array::from(pool.residual.clone())),
        ),
        (
            "energy",
            false,
            Arc::new(Float64Array::from(pool.energy.clone())),
        ),
    ];
    write_atomic("out", path, overwrite, columns, metadata)
}

/// Writes a direct-fitting openings file.
pub fn write_openings(
    path: &Path,
    openings: &OpeningsData,
    metadata: &Value,
    overwrite: bool,
) -> Result<()> {
    let columns: Vec<(&str, bool, ArrayRef)> = vec![
        (
            "opening_id",
            false,
            Arc::new(UInt64Array::from(openings.opening_id.clone())),
        ),
        ("direction", false, list_array(&openings.directions, 3)),
        (
            "width",
            false,
            Arc::new(Float64Array::from(openings.widths.clone())),
        ),
        (
            "fitted",
            false,
            Arc::new(BooleanArray::from(
                openings
                    .sample_id
                    .iter()
                    .map(Option::is_some)
                    .collect::<Vec<_>>(),
            )),
        ),
        (
            "sample_id",
            true,
            Arc::new(UInt64Array::from(openings.sample_id.clone())),
        ),
        (
            "label_width",
            true,
            Arc::new(Float64Array::from(openings.label_width.clone())),
        ),
    ];
    write_atomic("out", path, overwrite, columns, metadata)
}

/// Writes an inverse-fitting file.
pub fn write_inverse(
    path: &Path,
    inverse: &InverseData,
    metadata: &Value,
    overwrite: bool,
) -> Result<()> {
    let columns: Vec<(&str, bool, ArrayRef)> = vec![
        (
            "sample_id",
            false,
            Arc::new(UInt64Array::from(inverse.sample_id.clone())),
        ),
        ("direction", false, list_array(&inverse.directions, 3)),
        (
            "width",
            false,
            Arc::new(Float64Array::from(inverse.widths.clone())),
        ),
        (
            "method",
            false,
            Arc::new(StringArray::from(vec![
                inverse.method.as_str();
                inverse.len()
            ])),
        ),
    ];
    write_atomic("out", path, overwrite, columns, metadata)
}

fn column<'a, T: 'static>(
    batch: &'a RecordBatch,
    path: &Path,
    name: &str,
    want: &str,
) -> Result<&'a T> {
    batch
        .column_by_name(name)
        .and_then(|c| c.as_any().downcast_ref::<T>())
        .ok_or_else(|| {
            InputError::new(
                "pool",
                format!(
                    "{}: column {name:?} is missing or not {want}",
                    path.display()
                ),
            )
        })
}

fn list_values(batch: &RecordBatch, path: &Path, name: &str, size: usize) -> Result<Vec<f64>> {
    let list: &FixedSizeListArray = column(batch, path, name, &format!("Array[f64, {size}]"))?;
    let values = list.values().as_any().downcast_ref::<Float64Array>();
    match values {
        Some(v) if list.value_length() as usize == size && list.null_count() == 0 => {
            let offset = list.offset() * size;
            Ok(v.values()[offset..offset + list.len() * size].to_vec())
        }
        _ => Err(InputError::new(
            "pool",
            format!(
                "{}: column {name:?} is not Array[f64, {size}]",
                path.display()
            ),
        )),
    }
}

/// Reads and validates a pool file: schema version, kind, structure (the given one, or
/// the one stored in the file), columns, and the content digest.
pub fn read_pool(
    path: &Path,
    structure: Option<&Structure>,
) -> Result<(Structure, PoolData, Value)> {
    let file = File::open(path).map_err(|e| io_error("pool", path, "cannot open", e))?;
    let builder = ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(|e| io_error("pool", path, "is not a readable Parquet file", e))?;
    let text = builder
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .and_then(|kv| kv.iter().find(|k| k.key == METADATA_KEY))
        .and_then(|k| k.value.clone())
        .ok_or_else(|| {
            InputError::new(
                "pool",
                format!(
                    "{}: has no {METADATA_KEY:?} metadata (not a tensegrity_rs dataset)",
                    path.display()
                ),
            )
        })?;
    let shown = path.display().to_string();
    let meta = parse_metadata("pool", &shown, &text, "pool", structure)?;
    let structure = match structure {
        Some(s) => s.clone(),
        None => super::structure_from_json(&meta["structure"])?,
    };
    let reader = builder
        .build()
        .map_err(|e| io_error("pool", path, "is not a readable Parquet file", e))?;
    let (m, dof) = (structure.num_members(), structure.dof());
    let mut pool = PoolData::default();
    for batch in reader {
        let batch = batch.map_err(|e| io_error("pool", path, "is corrupted", e))?;
        let ids: &UInt64Array = column(&batch, path, "sample_id", "u64")?;
        let flags = |name| -> Result<Vec<bool>> {
            let c: &BooleanArray = column(&batch, path, name, "bool")?;
            Ok((0..c.len()).map(|k| c.value(k)).collect())
        };
        let floats = |name| -> Result<Vec<f64>> {
            let c: &Float64Array = column(&batch, path, name, "f64")?;
            Ok(c.values().to_vec())
        };
        let iterations: &UInt32Array = column(&batch, path, "iterations", "u32")?;
        pool.extend(PoolData {
            sample_id: ids.values().to_vec(),
            rest_lengths: list_values(&batch, path, "rest_lengths", m)?,
            positions: list_values(&batch, path, "positions", dof)?,
            converged: flags("converged")?,
            stable: flags("stable")?,
            iterations: iterations.values().to_vec(),
            residual: floats("residual")?,
            energy: floats("energy")?,
        });
    }
    pool.check(&structure)?;
    if meta["digest"].as_str() != Some(pool.digest().as_str()) {
        return Err(InputError::new(
            "pool",
            format!(
                "{}: content does not match its digest {} (corrupted or edited file)",
                path.display(),
                meta["digest"]
            ),
        ));
    }
    Ok((structure, pool, meta))
}
