//! Parquet files (arrow writer and reader): the schema of `docs/dataset-schema.md`. The CLI
//! writes with it; the CLI and the Python package read with it.
//!
//! Writes are atomic and exclusive ([`super::files`]); reads check the file with the checks
//! of [`super::table`], the same ones the Python package runs.

use super::table::{self, Column, ColumnType, Kind, Table, Values};
use super::{files, parse_metadata, PoolData, METADATA_KEY};
use crate::error::{InputError, Result};
use crate::structure::Structure;
use arrow_array::cast::AsArray;
use arrow_array::types::{Float64Type, UInt32Type, UInt64Type};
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

fn with_nulls<T: Copy>(values: &[T], valid: &[bool]) -> Vec<Option<T>> {
    values
        .iter()
        .zip(valid)
        .map(|(v, &ok)| ok.then_some(*v))
        .collect()
}

fn arrow_array(ty: ColumnType, column: &Column) -> ArrayRef {
    let item = || Arc::new(Field::new("item", DataType::Float64, true));
    let k = match ty {
        ColumnType::F64List(k) | ColumnType::BoolList(k) => k,
        _ => 1,
    };
    match (&column.values, column.valid.as_deref()) {
        (Values::U64(v), None) => Arc::new(UInt64Array::from(v.clone())),
        (Values::U64(v), Some(ok)) => Arc::new(UInt64Array::from(with_nulls(v, ok))),
        (Values::U32(v), None) => Arc::new(UInt32Array::from(v.clone())),
        (Values::U32(v), Some(ok)) => Arc::new(UInt32Array::from(with_nulls(v, ok))),
        (Values::F64(v), None) => Arc::new(Float64Array::from(v.clone())),
        (Values::F64(v), Some(ok)) => Arc::new(Float64Array::from(with_nulls(v, ok))),
        (Values::Bool(v), None) => Arc::new(BooleanArray::from(v.clone())),
        (Values::Bool(v), Some(ok)) => Arc::new(BooleanArray::from(with_nulls(v, ok))),
        (Values::Str(v), valid) => Arc::new(
            v.iter()
                .enumerate()
                .map(|(i, s)| valid.is_none_or(|ok| ok[i]).then_some(s.as_str()))
                .collect::<StringArray>(),
        ),
        (Values::F64List(v), None) => Arc::new(FixedSizeListArray::new(
            item(),
            k as i32,
            Arc::new(Float64Array::from(v.clone())),
            None,
        )),
        // Never nullable (only pools have it), so no validity.
        (Values::BoolList(v), _) => Arc::new(FixedSizeListArray::new(
            Arc::new(Field::new("item", DataType::Boolean, true)),
            k as i32,
            Arc::new(BooleanArray::from(v.clone())),
            None,
        )),
        (Values::F64List(v), Some(ok)) => {
            Arc::new(
                FixedSizeListArray::from_iter_primitive::<Float64Type, _, _>(
                    v.chunks(k.max(1)).zip(ok).map(|(row, &present)| {
                        present.then(|| row.iter().map(|&x| Some(x)).collect::<Vec<_>>())
                    }),
                    k as i32,
                ),
            )
        }
    }
}

/// Writes `table` to `path` (atomically, exclusively unless `overwrite`) with the metadata
/// `meta` sealed from the table ([`table::seal`]: counts, digest, schema version), so a
/// file's metadata always describes its rows; returns the sealed metadata. `argument` names
/// the destination in errors.
pub fn write_table(
    argument: &str,
    path: &Path,
    overwrite: bool,
    table: &Table,
    mut meta: Value,
) -> Result<Value> {
    files::check_destination(argument, path, overwrite)?;
    table::seal(&mut meta, table);
    let (fields, arrays): (Vec<Field>, Vec<ArrayRef>) = table
        .columns()
        .map(|(spec, column)| {
            let a = arrow_array(spec.ty, column);
            (
                Field::new(spec.name, a.data_type().clone(), spec.nullable),
                a,
            )
        })
        .unzip();
    let schema = Arc::new(Schema::new(fields));
    let batch = RecordBatch::try_new(schema.clone(), arrays)
        .map_err(|e| files::io_error(argument, path, "could not assemble the table", e))?;
    let props = WriterProperties::builder()
        .set_compression(Compression::SNAPPY)
        .set_key_value_metadata(Some(vec![KeyValue::new(
            METADATA_KEY.to_string(),
            meta.to_string(),
        )]))
        .build();
    files::write_atomic(argument, path, overwrite, |file| {
        let write = |e| files::io_error(argument, path, "cannot write", e);
        let mut writer = ArrowWriter::try_new(file, schema, Some(props)).map_err(write)?;
        writer.write(&batch).map_err(write)?;
        writer.into_inner().map_err(write)
    })?;
    Ok(meta)
}

/// The column type an Arrow dtype holds, if it is one of the schema's.
fn column_type(t: &DataType) -> Option<ColumnType> {
    Some(match t {
        DataType::UInt64 => ColumnType::U64,
        DataType::UInt32 => ColumnType::U32,
        DataType::Float64 => ColumnType::F64,
        DataType::Boolean => ColumnType::Bool,
        DataType::Utf8 | DataType::LargeUtf8 | DataType::Utf8View => ColumnType::Str,
        DataType::FixedSizeList(f, k) if *f.data_type() == DataType::Float64 => {
            ColumnType::F64List(usize::try_from(*k).ok()?)
        }
        DataType::FixedSizeList(f, k) if *f.data_type() == DataType::Boolean => {
            ColumnType::BoolList(usize::try_from(*k).ok()?)
        }
        _ => return None,
    })
}

/// Appends the rows of `array` (of the checked type `ty`) to `values`, their presence to
/// `valid` (a list row is absent when it or any of its values is null).
fn append(
    ty: ColumnType,
    array: &dyn Array,
    values: &mut Values,
    valid: &mut Vec<bool>,
) -> Option<()> {
    let rows = 0..array.len();
    valid.extend(rows.clone().map(|i| array.is_valid(i)));
    match values {
        Values::U64(v) => v.extend(array.as_primitive_opt::<UInt64Type>()?.values().iter()),
        Values::U32(v) => v.extend(array.as_primitive_opt::<UInt32Type>()?.values().iter()),
        Values::F64(v) => v.extend(array.as_primitive_opt::<Float64Type>()?.values().iter()),
        Values::Bool(v) => v.extend(array.as_boolean_opt()?.values().iter()),
        Values::Str(v) => {
            let text = |i| -> Option<String> {
                let s = if let Some(a) = array.as_string_opt::<i32>() {
                    a.value(i)
                } else if let Some(a) = array.as_string_opt::<i64>() {
                    a.value(i)
                } else {
                    array.as_string_view_opt()?.value(i)
                };
                Some(s.to_string())
            };
            for i in rows {
                v.push(text(i)?);
            }
        }
        Values::F64List(v) => {
            let ColumnType::F64List(k) = ty else {
                return None;
            };
            let (child, items) = fixed_list_items(array, k, valid)?;
            let floats = child.as_primitive_opt::<Float64Type>()?;
            v.extend(&floats.values()[items]);
        }
        Values::BoolList(v) => {
            let ColumnType::BoolList(k) = ty else {
                return None;
            };
            let (child, items) = fixed_list_items(array, k, valid)?;
            let flags = child.as_boolean_opt()?;
            v.extend(items.map(|i| flags.value(i)));
        }
    }
    Some(())
}

/// The child array of a fixed-size list column of `k` items per row, and the range of its
/// items that this batch's rows hold; a row is valid only where all its items are (the
/// last `list.len()` entries of `valid` are this batch's rows).
fn fixed_list_items<'a>(
    array: &'a dyn Array,
    k: usize,
    valid: &mut [bool],
) -> Option<(&'a ArrayRef, std::ops::Range<usize>)> {
    let list = array.as_fixed_size_list_opt()?;
    let child = list.values();
    let start = if list.is_empty() {
        0
    } else {
        list.value_offset_at(0)
    };
    let first = valid.len() - list.len();
    for (row, ok) in valid[first..].iter_mut().enumerate() {
        *ok = *ok && (0..k).all(|j| child.is_valid(start + row * k + j));
    }
    Some((child, start..start + list.len() * k))
}

fn empty(ty: ColumnType) -> Values {
    match ty {
        ColumnType::U64 => Values::U64(Vec::new()),
        ColumnType::U32 => Values::U32(Vec::new()),
        ColumnType::F64 => Values::F64(Vec::new()),
        ColumnType::Bool => Values::Bool(Vec::new()),
        ColumnType::Str => Values::Str(Vec::new()),
        ColumnType::F64List(_) => Values::F64List(Vec::new()),
        ColumnType::BoolList(_) => Values::BoolList(Vec::new()),
    }
}

/// Reads and checks a dataset file of one of `kinds` (the first when the file is of none
/// of them, so that the error names it): a regular file, Parquet, its metadata (schema
/// version, kind, structure: the given one or the one stored in the file), its columns
/// (names, dtypes, nulls), its values and its content against the metadata (counts,
/// digest). `argument` names the file in errors. Returns the structure, the table and the
/// metadata. The one reader: both CLIs and the Python package read through it (a damaged
/// file is an error here, never an abort in another reader).
pub fn read_table(
    argument: &str,
    path: &Path,
    kinds: &[Kind],
    structure: Option<&Structure>,
) -> Result<(Structure, Table, Value)> {
    // The parquet crate asserts on some damaged footers instead of returning an error:
    // such a file is corrupted input, so the panic becomes this error (no state is shared
    // with the caller, so nothing is left half-updated).
    std::panic::catch_unwind(|| read_checked(argument, path, kinds, structure)).unwrap_or_else(
        |panic| {
            let why = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_default();
            Err(InputError::new(
                argument,
                format!(
                    "{}: is corrupted (the Parquet reader failed: {why})",
                    path.display()
                ),
            ))
        },
    )
}

fn read_checked(
    argument: &str,
    path: &Path,
    kinds: &[Kind],
    structure: Option<&Structure>,
) -> Result<(Structure, Table, Value)> {
    files::check_regular_file(argument, path)?;
    let shown = path.display().to_string();
    let fail = |problem: String| InputError::new(argument, format!("{shown}: {problem}"));
    let file = File::open(path).map_err(|e| files::io_error(argument, path, "cannot open", e))?;
    let builder = ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(|e| files::io_error(argument, path, "is not a readable Parquet file", e))?;
    let text = builder
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .and_then(|kv| kv.iter().find(|k| k.key == METADATA_KEY))
        .and_then(|k| k.value.clone())
        .ok_or_else(|| {
            fail(format!(
                "has no {METADATA_KEY:?} metadata (not a tensegrity_rs dataset)"
            ))
        })?;
    let stored = serde_json::from_str::<Value>(&text).ok();
    let stored = stored
        .as_ref()
        .and_then(|m| m["kind"].as_str()?.parse::<Kind>().ok());
    let kind = match stored {
        Some(k) if kinds.contains(&k) => k,
        _ => *kinds
            .first()
            .ok_or_else(|| InputError::new(argument, "no kind to read"))?,
    };
    let meta = parse_metadata(argument, &shown, &text, kind.as_str(), structure)?;
    let structure = match structure {
        Some(s) => s.clone(),
        None => super::structure_from_json(&meta["structure"])?,
    };
    let found: Vec<(String, String)> = builder
        .schema()
        .fields()
        .iter()
        .map(|f| {
            let ty = column_type(f.data_type());
            let name = ty.map_or_else(|| f.data_type().to_string(), |t| t.to_string());
            (f.name().clone(), name)
        })
        .collect();
    // `parse_metadata` accepted only readable versions.
    let version = meta["schema_version"]
        .as_u64()
        .unwrap_or(super::SCHEMA_VERSION);
    table::check_columns(kind, &structure, version, &found).map_err(fail)?;
    let specs = table::schema_of_version(kind, &structure, version);
    let mut columns: Vec<(Values, Vec<bool>)> =
        specs.iter().map(|s| (empty(s.ty), Vec::new())).collect();
    let reader = builder
        .build()
        .map_err(|e| files::io_error(argument, path, "is not a readable Parquet file", e))?;
    for batch in reader {
        let batch = batch.map_err(|e| files::io_error(argument, path, "is corrupted", e))?;
        for (spec, (values, valid)) in specs.iter().zip(&mut columns) {
            batch
                .column_by_name(spec.name)
                .and_then(|a| append(spec.ty, a.as_ref(), values, valid))
                .ok_or_else(|| fail(format!("column {:?} is not {}", spec.name, spec.ty)))?;
        }
    }
    let columns = columns
        .into_iter()
        .map(|(values, valid)| Column {
            values,
            valid: (!valid.iter().all(|&v| v)).then_some(valid),
        })
        .collect();
    let table = Table::of_version(kind, &structure, columns, version).map_err(fail)?;
    table::verify(&meta, &table).map_err(fail)?;
    let table = table.with_derived_slack(&structure);
    Ok((structure, table, meta))
}

/// Reads and checks a pool file ([`read_table`]); `--pool` names it in errors.
pub fn read_pool(
    path: &Path,
    structure: Option<&Structure>,
) -> Result<(Structure, PoolData, Value)> {
    let (structure, table, meta) = read_table("pool", path, &[Kind::Pool], structure)?;
    let pool = PoolData::from_table(table, table::keep_slack(&meta))?;
    Ok((structure, pool, meta))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::{InverseData, OpeningsData};
    use crate::presets::six_bar;
    use serde_json::json;

    fn scratch(name: &str) -> std::path::PathBuf {
        let dir =
            std::env::temp_dir().join(format!("tensegrity-parquet-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn meta(kind: &str) -> Value {
        json!({
            "schema_version": 2,
            "kind": kind,
            "structure": super::super::structure_json(&six_bar()),
        })
    }

    #[test]
    fn labels_round_trip_with_their_nulls_and_digest() {
        let (s, dir) = (six_bar(), scratch("labels"));
        let openings = OpeningsData {
            opening_id: vec![4, 5, 6],
            directions: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            widths: vec![0.5, 0.4, 0.3],
            sample_id: vec![Some(2), None, Some(0)],
            label_width: vec![Some(0.45), None, Some(0.29)],
        };
        let table = openings.table(&s).unwrap();
        let path = dir.join("o.parquet");
        let written = write_table("out", &path, false, &table, meta("openings")).unwrap();
        assert_eq!(
            written["counts"],
            json!({"openings": 3, "fitted": 2, "unfitted": 1})
        );
        let (_, back, read) = read_table("labels", &path, &[Kind::Openings], Some(&s)).unwrap();
        assert_eq!(back, table);
        assert_eq!(read["digest"], json!(table.digest()));
        let e = read_table("labels", &path, &[Kind::Pool], Some(&s)).unwrap_err();
        assert!(e.problem.contains("expected a \"pool\" file"), "{e}");

        let inverse = InverseData {
            sample_id: vec![0, 3],
            directions: vec![0.0, 0.0, 1.0, 0.0, 1.0, 0.0],
            widths: vec![0.42, 0.43],
            method: "svd".into(),
        };
        let table = inverse.table(&s).unwrap();
        let path = dir.join("i.parquet");
        write_table("out", &path, false, &table, meta("inverse")).unwrap();
        let e = write_table("out", &path, false, &table, meta("inverse")).unwrap_err();
        assert!(e.problem.contains("exists"), "{e}");
        let (_, back, _) = read_table("labels", &path, &[Kind::Inverse], None).unwrap();
        assert_eq!(back, table);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
