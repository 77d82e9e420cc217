//! Dataset tables in canonical form, and the checks of a file's columns and content.
//!
//! One owner for what a file may hold (`docs/dataset-schema.md`): the schema of each kind,
//! the column checks (names, dtypes, nulls, lengths, label consistency), the counts and
//! the SHA-256 content digest that the metadata stores, and their verification on read.
//! The CLI's Parquet reader and writer ([`super::parquet`]) and the Python package (via
//! the bindings) both build a [`Table`] and call these, so both languages refuse the same
//! files with the same messages.

use super::SCHEMA_VERSION;
use crate::energy::{energy_gradient, max_node_force};
use crate::structure::Structure;
use serde_json::{json, Value};
use sha2::{Digest, Sha256};
use std::fmt;

/// The kinds of dataset file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// Equilibria from random rest lengths.
    Pool,
    /// Direct-fitting openings (eq. 10).
    Openings,
    /// Inverse-fitting openings (eq. 11).
    Inverse,
}

crate::names::named_enum!(Kind, "kind", { Pool => "pool", Openings => "openings", Inverse => "inverse" });

/// The dtype of a column; its [`fmt::Display`] is the name both readers report.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ColumnType {
    U64,
    U32,
    F64,
    Bool,
    Str,
    /// `k` f64 per row: Arrow `FixedSizeList<Float64>`, polars `Array(Float64, k)`.
    F64List(usize),
    /// `k` booleans per row: Arrow `FixedSizeList<Boolean>`, polars `Array(Boolean, k)`.
    BoolList(usize),
}

impl fmt::Display for ColumnType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::U64 => write!(f, "UInt64"),
            Self::U32 => write!(f, "UInt32"),
            Self::F64 => write!(f, "Float64"),
            Self::Bool => write!(f, "Boolean"),
            Self::Str => write!(f, "String"),
            Self::F64List(k) => write!(f, "Array[Float64, {k}]"),
            Self::BoolList(k) => write!(f, "Array[Boolean, {k}]"),
        }
    }
}

/// One column of a kind's schema.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ColumnSpec {
    pub name: &'static str,
    pub ty: ColumnType,
    /// Whether rows may be null (only the labels of unfitted openings).
    pub nullable: bool,
}

/// The pool column added in schema version 3: per member, a cable shorter than its rest
/// length (`validity::slack_flags`). Older pools lack it; their readers derive it.
pub const SLACK: &str = "slack";

/// Whether a pool's `usable` rule keeps samples with a slack cable: its metadata's
/// `keep_slack`, true where absent (pools before schema version 3 counted every converged
/// and stable sample usable).
pub fn keep_slack(meta: &Value) -> bool {
    meta["keep_slack"].as_bool().unwrap_or(true)
}

/// The columns of a file of `kind` and schema `version`, in file order: [`schema`] less
/// the columns added after `version`.
pub fn schema_of_version(kind: Kind, structure: &Structure, version: u64) -> Vec<ColumnSpec> {
    let mut specs = schema(kind, structure);
    if version < 3 {
        specs.retain(|s| s.name != SLACK);
    }
    specs
}

/// The columns of a file of `kind`, in file order (`docs/dataset-schema.md`).
pub fn schema(kind: Kind, structure: &Structure) -> Vec<ColumnSpec> {
    use ColumnType::*;
    let col = |name, ty| ColumnSpec {
        name,
        ty,
        nullable: false,
    };
    match kind {
        Kind::Pool => vec![
            col("sample_id", U64),
            col("rest_lengths", F64List(structure.num_members())),
            col("positions", F64List(structure.dof())),
            col("converged", Bool),
            col("stable", Bool),
            col("iterations", U32),
            col("residual", F64),
            col("energy", F64),
            col(SLACK, BoolList(structure.num_members())),
        ],
        Kind::Openings => vec![
            col("opening_id", U64),
            col("direction", F64List(3)),
            col("width", F64),
            col("fitted", Bool),
            ColumnSpec {
                nullable: true,
                ..col("sample_id", U64)
            },
            ColumnSpec {
                nullable: true,
                ..col("label_width", F64)
            },
        ],
        Kind::Inverse => vec![
            col("sample_id", U64),
            col("direction", F64List(3)),
            col("width", F64),
            col("method", Str),
        ],
    }
}

/// Checks a file's columns, given as `(name, dtype name)` in any order, against the schema
/// of `kind` and `version`: every column present with its dtype ([`ColumnType`]'s
/// display), no other. Returns every problem found, joined, or `Ok`.
pub fn check_columns(
    kind: Kind,
    structure: &Structure,
    version: u64,
    columns: &[(String, String)],
) -> std::result::Result<(), String> {
    let specs = schema_of_version(kind, structure, version);
    let mut problems = Vec::new();
    for spec in &specs {
        let want = spec.ty.to_string();
        match columns.iter().find(|(name, _)| name == spec.name) {
            None => problems.push(format!("has no column {:?} ({want})", spec.name)),
            Some((_, got)) if *got != want => {
                problems.push(format!("column {:?} is {got}, expected {want}", spec.name))
            }
            Some(_) => {}
        }
    }
    for (name, _) in columns {
        if !specs.iter().any(|s| s.name == name) {
            problems.push(format!(
                "has an extra column {name:?} (not in the {} schema)",
                kind.as_str()
            ));
        }
    }
    match problems.is_empty() {
        true => Ok(()),
        false => Err(problems.join("; ")),
    }
}

/// The values of a column; a [`ColumnType::F64List`] column is flat, row-major.
#[derive(Clone, Debug, PartialEq)]
pub enum Values {
    U64(Vec<u64>),
    U32(Vec<u32>),
    F64(Vec<f64>),
    Bool(Vec<bool>),
    Str(Vec<String>),
    F64List(Vec<f64>),
    BoolList(Vec<bool>),
}

impl Values {
    fn fits(&self, ty: ColumnType) -> bool {
        matches!(
            (self, ty),
            (Values::U64(_), ColumnType::U64)
                | (Values::U32(_), ColumnType::U32)
                | (Values::F64(_), ColumnType::F64)
                | (Values::Bool(_), ColumnType::Bool)
                | (Values::Str(_), ColumnType::Str)
                | (Values::F64List(_), ColumnType::F64List(_))
                | (Values::BoolList(_), ColumnType::BoolList(_))
        )
    }

    fn len(&self) -> usize {
        match self {
            Values::U64(v) => v.len(),
            Values::U32(v) => v.len(),
            Values::F64(v) | Values::F64List(v) => v.len(),
            Values::Bool(v) | Values::BoolList(v) => v.len(),
            Values::Str(v) => v.len(),
        }
    }
}

/// A column: its values and, where some row is null, which rows are present (a [`Table`]
/// sets the values of null rows to zero, so equal tables hold equal values).
#[derive(Clone, Debug, PartialEq)]
pub struct Column {
    pub values: Values,
    pub valid: Option<Vec<bool>>,
}

impl Column {
    /// A column without nulls.
    pub fn new(values: Values) -> Self {
        Self {
            values,
            valid: None,
        }
    }

    fn is_valid(&self, row: usize) -> bool {
        self.valid.as_ref().is_none_or(|v| v[row])
    }

    /// Sets the values of null rows (of `width` values each) to zero.
    fn clear_nulls(&mut self, width: usize) {
        let Some(valid) = &self.valid else {
            return;
        };
        for (row, _) in valid.iter().enumerate().filter(|(_, &ok)| !ok) {
            match &mut self.values {
                Values::U64(v) => v[row] = 0,
                Values::U32(v) => v[row] = 0,
                Values::Bool(v) => v[row] = false,
                Values::BoolList(v) => v[row * width..(row + 1) * width].fill(false),
                Values::Str(v) => v[row].clear(),
                Values::F64(v) | Values::F64List(v) => v[row * width..(row + 1) * width].fill(0.0),
            }
        }
    }
}

/// A checked table of one kind: its columns in schema order.
#[derive(Clone, Debug, PartialEq)]
pub struct Table {
    kind: Kind,
    specs: Vec<ColumnSpec>,
    columns: Vec<Column>,
    rows: usize,
}

impl Table {
    /// Checks `columns` (in schema order) against the schema of `kind`: dtypes, lengths,
    /// no nulls outside nullable columns, and, for openings, that `fitted` is true exactly
    /// where `sample_id` and `label_width` are present.
    pub fn new(
        kind: Kind,
        structure: &Structure,
        columns: Vec<Column>,
    ) -> std::result::Result<Self, String> {
        Self::of_version(kind, structure, columns, SCHEMA_VERSION)
    }

    /// [`Table::new`] for the schema of `version` (a file read back: its digest and counts
    /// are over the columns it was written with).
    pub fn of_version(
        kind: Kind,
        structure: &Structure,
        mut columns: Vec<Column>,
        version: u64,
    ) -> std::result::Result<Self, String> {
        let specs = schema_of_version(kind, structure, version);
        if columns.len() != specs.len() {
            return Err(format!(
                "has {} columns, the {} schema {}",
                columns.len(),
                kind.as_str(),
                specs.len()
            ));
        }
        let width = |spec: &ColumnSpec| match spec.ty {
            ColumnType::F64List(k) | ColumnType::BoolList(k) => k,
            _ => 1,
        };
        let rows = columns[0].values.len() / width(&specs[0]).max(1);
        for (spec, column) in specs.iter().zip(&mut columns) {
            let name = spec.name;
            if !column.values.fits(spec.ty) {
                return Err(format!("column {name:?} is not {}", spec.ty));
            }
            let (got, want) = (column.values.len(), rows * width(spec));
            if got != want {
                return Err(format!(
                    "column {name:?} has {got} values, expected {want} for {rows} rows"
                ));
            }
            if let Some(valid) = &column.valid {
                if valid.len() != rows {
                    return Err(format!(
                        "column {name:?} has {} validity flags for {rows} rows",
                        valid.len()
                    ));
                }
                let nulls = valid.iter().filter(|&&v| !v).count();
                if nulls > 0 && !spec.nullable {
                    return Err(format!(
                        "column {name:?} has {nulls} null value(s) (it is not nullable)"
                    ));
                }
            }
            column.clear_nulls(width(spec));
        }
        let table = Self {
            kind,
            specs,
            columns,
            rows,
        };
        if kind == Kind::Openings {
            table.check_labels()?;
        }
        table.check_values(structure)?;
        Ok(table)
    }

    /// The value rules dtypes cannot state: ids unique (labels join on them); rest lengths
    /// finite and >= 0; usable pool rows with finite positions and residual, and in
    /// equilibrium (the net node force recomputed from the row is its residual); opening
    /// normals unit, widths finite and positive (inverse: >= 0), labels no wider than
    /// their opening.
    fn check_values(&self, structure: &Structure) -> std::result::Result<(), String> {
        let floats = |name: &str| match self.column(name).map(|c| &c.values) {
            Some(Values::F64(v) | Values::F64List(v)) => v.as_slice(),
            _ => &[],
        };
        let bad_row = |values: &[f64], per_row: usize, ok: &dyn Fn(f64) -> bool| {
            values
                .iter()
                .position(|&v| !ok(v))
                .map(|k| k / per_row.max(1))
        };
        let id = if self.kind == Kind::Openings {
            "opening_id"
        } else {
            "sample_id"
        };
        if let Some(Values::U64(ids)) = self.column(id).map(|c| &c.values) {
            let mut seen = std::collections::HashSet::with_capacity(ids.len());
            if let Some(row) = ids.iter().position(|i| !seen.insert(*i)) {
                return Err(format!(
                    "row {row}: {id} {} repeats an earlier row",
                    ids[row]
                ));
            }
        }
        let fail = |row: usize, what: &str| Err(format!("row {row}: {what}"));
        match self.kind {
            Kind::Pool => {
                let rest = floats("rest_lengths");
                let m = rest.len() / self.rows.max(1);
                if let Some(row) = bad_row(rest, m, &|v| v.is_finite() && v >= 0.0) {
                    return fail(row, "rest_lengths must be finite and >= 0");
                }
                let (converged, stable) = (self.bools("converged"), self.bools("stable"));
                let (positions, residual) = (floats("positions"), floats("residual"));
                let dof = positions.len() / self.rows.max(1);
                let mut grad = vec![0.0; dof];
                for row in 0..self.rows {
                    let usable =
                        converged.is_some_and(|c| c[row]) && stable.is_some_and(|s| s[row]);
                    if !usable {
                        continue;
                    }
                    let x = &positions[row * dof..(row + 1) * dof];
                    let r = residual.get(row).copied().unwrap_or(0.0);
                    if !(x.iter().all(|v| v.is_finite()) && r.is_finite() && r >= 0.0) {
                        return fail(
                            row,
                            "is usable but its positions or residual are not finite",
                        );
                    }
                    // Round-off of the recomputation is ~1e-14; the slack is far above it.
                    energy_gradient(structure, x, &rest[row * m..(row + 1) * m], &mut grad);
                    let force = max_node_force(&grad);
                    if force > 1.001 * r + 1e-9 {
                        return fail(
                            row,
                            &format!(
                                "is usable but not an equilibrium of its rest lengths \
                                 (net node force {force:.3e}, residual {r:.3e})"
                            ),
                        );
                    }
                    if let Some(Values::BoolList(flags)) = self.column(SLACK).map(|c| &c.values) {
                        let rho = &rest[row * m..(row + 1) * m];
                        let derived = crate::validity::slack_flags(structure, rho, x);
                        if flags[row * m..(row + 1) * m] != derived[..] {
                            return fail(
                                row,
                                "slack does not match its rest lengths and positions",
                            );
                        }
                    }
                }
            }
            Kind::Openings | Kind::Inverse => {
                let unit = |d: &[f64]| {
                    let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                    (n - 1.0).abs() <= 1e-9
                };
                if let Some(row) = floats("direction").chunks_exact(3).position(|d| !unit(d)) {
                    return fail(row, "direction is not a unit vector");
                }
                let low = if self.kind == Kind::Openings {
                    f64::MIN_POSITIVE
                } else {
                    0.0
                };
                let widths = floats("width");
                if let Some(row) = bad_row(widths, 1, &|w| w.is_finite() && w >= low) {
                    return fail(row, "width must be finite and > 0 (inverse: >= 0)");
                }
                if let Some(fitted) = self.bools("fitted") {
                    let label = floats("label_width");
                    for (row, _) in fitted.iter().enumerate().filter(|(_, f)| **f) {
                        let (l, w) = (label[row], widths[row]);
                        if !(l.is_finite() && l >= 0.0 && l <= w * (1.0 + 1e-12)) {
                            return fail(row, "label_width must be finite, >= 0 and <= width");
                        }
                    }
                }
            }
        }
        Ok(())
    }

    fn check_labels(&self) -> std::result::Result<(), String> {
        let fitted = self.bools("fitted").unwrap_or_default();
        let (Some(id), Some(width)) = (self.column("sample_id"), self.column("label_width")) else {
            return Ok(());
        };
        for (row, &f) in fitted.iter().enumerate() {
            let (a, b) = (id.is_valid(row), width.is_valid(row));
            if a != f || b != f {
                let shown = |present| if present { "set" } else { "null" };
                return Err(format!(
                    "row {row}: fitted is {f} but sample_id is {} and label_width is {} \
                     (labels are null exactly when fitted is false)",
                    shown(a),
                    shown(b)
                ));
            }
        }
        Ok(())
    }

    pub fn kind(&self) -> Kind {
        self.kind
    }

    pub fn rows(&self) -> usize {
        self.rows
    }

    /// The columns with their specs, in schema order.
    pub fn columns(&self) -> impl Iterator<Item = (&ColumnSpec, &Column)> {
        self.specs.iter().zip(&self.columns)
    }

    /// Consumes the table: its columns in schema order.
    pub fn into_columns(self) -> Vec<Column> {
        self.columns
    }

    /// The column `name`, if the schema has it.
    pub fn column(&self, name: &str) -> Option<&Column> {
        self.columns().find(|(s, _)| s.name == name).map(|(_, c)| c)
    }

    fn bools(&self, name: &str) -> Option<&[bool]> {
        match self.column(name).map(|c| &c.values) {
            Some(Values::Bool(v)) => Some(v),
            _ => None,
        }
    }

    /// A pool read from a file of schema version < 3, its `slack` column derived from its
    /// rows (`validity::slack_flags`, as pool jobs compute it) once its digest and counts
    /// were verified over the columns it was written with; other tables unchanged.
    pub fn with_derived_slack(mut self, structure: &Structure) -> Self {
        if self.kind != Kind::Pool || self.column(SLACK).is_some() {
            return self;
        }
        let floats = |name| match self.column(name).map(|c| &c.values) {
            Some(Values::F64List(v)) => v.as_slice(),
            _ => &[],
        };
        let flags = crate::validity::slack_flags_batch(
            structure,
            floats("rest_lengths"),
            floats("positions"),
        );
        self.specs = schema(self.kind, structure);
        self.columns.push(Column::new(Values::BoolList(flags)));
        self
    }

    /// Per row of a pool, whether some cable is slack (None without a `slack` column).
    pub fn slack_rows(&self) -> Option<Vec<bool>> {
        match self.column(SLACK).map(|c| &c.values) {
            Some(Values::BoolList(v)) => {
                let m = v.len() / self.rows.max(1);
                Some(v.chunks(m.max(1)).map(|r| r.contains(&true)).collect())
            }
            _ => None,
        }
    }

    /// The counts stored in the metadata: pools `samples`, `converged`, `stable`, `slack`
    /// (samples with a slack cable; schema version 3 on), `usable` (converged, stable and,
    /// unless `keep_slack`, no slack cable), `excluded`; openings `openings`, `fitted`,
    /// `unfitted`; inverse `openings`.
    pub fn counts(&self, keep_slack: bool) -> Value {
        let ones = |v: &[bool]| v.iter().filter(|&&b| b).count();
        let flags = |name| self.bools(name).unwrap_or_default();
        let n = self.rows;
        match self.kind {
            Kind::Pool => {
                let (converged, stable) = (flags("converged"), flags("stable"));
                let slack = self.slack_rows();
                let usable = (0..n)
                    .filter(|&r| {
                        let taut = keep_slack || slack.as_ref().is_none_or(|s| !s[r]);
                        converged[r] && stable[r] && taut
                    })
                    .count();
                let mut counts = json!({
                    "samples": n,
                    "converged": ones(converged),
                    "stable": ones(stable),
                    "usable": usable,
                    "excluded": n - usable,
                });
                if let Some(slack) = slack {
                    counts["slack"] = json!(ones(&slack));
                }
                counts
            }
            Kind::Openings => {
                let fitted = ones(flags("fitted"));
                json!({"openings": n, "fitted": fitted, "unfitted": n - fitted})
            }
            Kind::Inverse => json!({ "openings": n }),
        }
    }

    /// The content digest `sha256:<64 hex>`: SHA-256 over the canonical bytes of the table
    /// (`docs/dataset-schema.md`): the kind, the row count, then column by column its name
    /// and every row's value, little-endian, with a presence byte per row of a nullable
    /// column (null rows hold zeros). It does not depend on how a file is encoded,
    /// compressed or cut into pages.
    pub fn digest(&self) -> String {
        let mut h = Sha256::new();
        let text = |h: &mut Sha256, s: &str| {
            h.update((s.len() as u64).to_le_bytes());
            h.update(s.as_bytes());
        };
        text(&mut h, self.kind.as_str());
        h.update((self.rows as u64).to_le_bytes());
        for (spec, column) in self.columns() {
            text(&mut h, spec.name);
            let width = column.values.len() / self.rows.max(1);
            let mut bytes = Vec::with_capacity(column.values.len() * 8 + self.rows);
            for row in 0..self.rows {
                if spec.nullable {
                    bytes.push(column.is_valid(row) as u8);
                }
                match &column.values {
                    Values::U64(v) => bytes.extend(v[row].to_le_bytes()),
                    Values::U32(v) => bytes.extend(v[row].to_le_bytes()),
                    Values::Bool(v) => bytes.push(v[row] as u8),
                    Values::BoolList(v) => v[row * width..(row + 1) * width]
                        .iter()
                        .for_each(|&b| bytes.push(b as u8)),
                    Values::F64(v) | Values::F64List(v) => v[row * width..(row + 1) * width]
                        .iter()
                        .for_each(|x| bytes.extend(x.to_bits().to_le_bytes())),
                    Values::Str(v) => {
                        bytes.extend((v[row].len() as u64).to_le_bytes());
                        bytes.extend(v[row].as_bytes());
                    }
                }
            }
            h.update(&bytes);
        }
        let hex: String = h.finalize().iter().map(|b| format!("{b:02x}")).collect();
        format!("sha256:{hex}")
    }

    /// The digest of schema version 1 pools: FNV-1a (64 bit) over the row count and every
    /// column's little-endian bytes (booleans one byte), in column order. Kept only to
    /// verify version-1 pool files.
    fn fnv1a64(&self) -> String {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        let mut write = |bytes: &[u8]| {
            for &b in bytes {
                h = (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01B3);
            }
        };
        write(&(self.rows as u64).to_le_bytes());
        for (_, column) in self.columns() {
            match &column.values {
                Values::U64(v) => v.iter().for_each(|x| write(&x.to_le_bytes())),
                Values::U32(v) => v.iter().for_each(|x| write(&x.to_le_bytes())),
                Values::Bool(v) | Values::BoolList(v) => v.iter().for_each(|&x| write(&[x as u8])),
                Values::F64(v) | Values::F64List(v) => {
                    v.iter().for_each(|x| write(&x.to_bits().to_le_bytes()))
                }
                Values::Str(v) => v.iter().for_each(|s| write(s.as_bytes())),
            }
        }
        format!("fnv1a64:{h:016x}")
    }
}

/// Sets the content fields of `meta` from `table`: `counts`, `digest` and the current
/// `schema_version`. Both writers seal the metadata they write, so a file's metadata always
/// describes its rows, whatever was done to the data in memory.
pub fn seal(meta: &mut Value, table: &Table) {
    let keep = keep_slack(meta);
    if let Value::Object(map) = meta {
        map.insert("schema_version".into(), json!(SCHEMA_VERSION));
        map.insert("counts".into(), table.counts(keep));
        map.insert("digest".into(), json!(table.digest()));
    }
}

/// Checks a file's rows against its metadata (parsed by [`super::parse_metadata`], so of a
/// readable `schema_version`): every count, then the content digest (`sha256` for version
/// 2; for version 1, FNV-1a for pools and none for labels).
pub fn verify(meta: &Value, table: &Table) -> std::result::Result<(), String> {
    let counts = table.counts(keep_slack(meta));
    let mut wrong = Vec::new();
    if let Value::Object(want) = &counts {
        for (key, value) in want {
            let stored = &meta["counts"][key];
            if stored != value {
                wrong.push(format!(
                    "counts.{key} is {stored} in the metadata but the rows have {value}"
                ));
            }
        }
    }
    if !wrong.is_empty() {
        return Err(format!("{} (corrupted or edited file)", wrong.join("; ")));
    }
    let digest = match (meta["schema_version"].as_u64(), table.kind) {
        (Some(1), Kind::Pool) => table.fnv1a64(),
        (Some(1), _) => return Ok(()),
        _ => table.digest(),
    };
    if meta["digest"].as_str() != Some(digest.as_str()) {
        return Err(format!(
            "content does not match its digest {} (corrupted or edited file)",
            meta["digest"].as_str().unwrap_or("(none)")
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::presets::six_bar;

    fn openings(fitted: Vec<bool>, ids: Option<Vec<bool>>) -> Vec<Column> {
        let n = fitted.len();
        vec![
            Column::new(Values::U64((0..n as u64).collect())),
            Column::new(Values::F64List([0.0, 0.0, 1.0].repeat(n))),
            Column::new(Values::F64(vec![0.5; n])),
            Column::new(Values::Bool(fitted.clone())),
            Column {
                values: Values::U64(vec![7; n]),
                valid: ids,
            },
            Column {
                values: Values::F64(vec![0.4; n]),
                valid: Some(fitted),
            },
        ]
    }

    /// Two openings, the first fitted.
    fn two_openings(s: &Structure) -> Table {
        let columns = openings(vec![true, false], Some(vec![true, false]));
        Table::new(Kind::Openings, s, columns).unwrap()
    }

    #[test]
    fn columns_are_checked_by_name_dtype_and_nothing_else() {
        let s = six_bar();
        let mut cols: Vec<(String, String)> = schema(Kind::Pool, &s)
            .iter()
            .map(|c| (c.name.to_string(), c.ty.to_string()))
            .collect();
        assert_eq!(cols[1].1, "Array[Float64, 30]");
        assert!(check_columns(Kind::Pool, &s, SCHEMA_VERSION, &cols).is_ok());
        cols.push(("extra".into(), "Int64".into()));
        cols[3].1 = "UInt8".into();
        cols.remove(0);
        let e = check_columns(Kind::Pool, &s, SCHEMA_VERSION, &cols).unwrap_err();
        assert!(e.contains("no column \"sample_id\" (UInt64)"), "{e}");
        assert!(
            e.contains("\"converged\" is UInt8, expected Boolean"),
            "{e}"
        );
        assert!(
            e.contains("extra column \"extra\" (not in the pool schema)"),
            "{e}"
        );
    }

    #[test]
    fn nulls_lengths_and_labels_are_checked() {
        let s = six_bar();
        let t = two_openings(&s);
        assert_eq!(
            t.counts(false),
            json!({"openings": 2, "fitted": 1, "unfitted": 1})
        );
        let e = Table::new(Kind::Openings, &s, openings(vec![true, false], None)).unwrap_err();
        assert!(
            e.contains("row 1: fitted is false but sample_id is set"),
            "{e}"
        );
        let mut cols = openings(vec![true], None);
        cols[3].valid = Some(vec![false]);
        let e = Table::new(Kind::Openings, &s, cols).unwrap_err();
        assert!(
            e.contains("\"fitted\" has 1 null value(s) (it is not nullable)"),
            "{e}"
        );
        let mut cols = openings(vec![true], None);
        cols[1] = Column::new(Values::F64List(vec![1.0; 4]));
        let e = Table::new(Kind::Openings, &s, cols).unwrap_err();
        assert!(e.contains("\"direction\" has 4 values, expected 3"), "{e}");
        let mut cols = openings(vec![true], None);
        cols[2] = Column::new(Values::U32(vec![1]));
        let e = Table::new(Kind::Openings, &s, cols).unwrap_err();
        assert!(e.contains("\"width\" is not Float64"), "{e}");
    }

    #[test]
    fn values_are_checked_where_dtypes_cannot() {
        let s = six_bar();
        let refused = |kind, cols| Table::new(kind, &s, cols).unwrap_err();
        let mut cols = openings(vec![true, false], Some(vec![true, false]));
        cols[0] = Column::new(Values::U64(vec![3, 3]));
        assert!(refused(Kind::Openings, cols).contains("row 1: opening_id 3 repeats"));
        let mut cols = openings(vec![true], Some(vec![true]));
        cols[1] = Column::new(Values::F64List(vec![0.0, 0.0, 2.0]));
        assert!(refused(Kind::Openings, cols).contains("not a unit vector"));
        for w in [0.0, -0.5, f64::NAN] {
            let mut cols = openings(vec![true], Some(vec![true]));
            cols[2] = Column::new(Values::F64(vec![w]));
            assert!(refused(Kind::Openings, cols).contains("width must be finite"));
        }
        let mut cols = openings(vec![true], Some(vec![true]));
        cols[5].values = Values::F64(vec![0.6]); // wider than its opening (0.5)
        assert!(refused(Kind::Openings, cols).contains("label_width"));
        // Pools: the nominal sample twice, then with a bad rest length, then non-finite.
        let pool = |ids: Vec<u64>, rest0: f64, x0: f64| {
            let n = ids.len();
            let mut rest = s.rest_lengths().repeat(n);
            rest[0] = rest0;
            let mut x = s.nominal_positions().repeat(n);
            x[0] = x0;
            vec![
                Column::new(Values::U64(ids)),
                Column::new(Values::F64List(rest)),
                Column::new(Values::F64List(x)),
                Column::new(Values::Bool(vec![true; n])),
                Column::new(Values::Bool(vec![true; n])),
                Column::new(Values::U32(vec![1; n])),
                Column::new(Values::F64(vec![0.0; n])),
                Column::new(Values::F64(vec![1.0; n])),
                Column::new(Values::BoolList(vec![false; n * s.num_members()])),
            ]
        };
        let x0 = s.nominal_positions()[0];
        assert!(Table::new(Kind::Pool, &s, pool(vec![0, 1], 0.25, x0)).is_ok());
        assert!(refused(Kind::Pool, pool(vec![4, 4], 0.25, x0)).contains("sample_id 4 repeats"));
        assert!(refused(Kind::Pool, pool(vec![0, 1], -0.1, x0)).contains("rest_lengths"));
        assert!(refused(Kind::Pool, pool(vec![0, 1], 0.25, f64::NAN)).contains("usable"));
        let moved = refused(Kind::Pool, pool(vec![0, 1], 0.25, x0 + 0.1));
        assert!(
            moved.contains("row 0: is usable but not an equilibrium"),
            "{moved}"
        );
        // A slack flag that its row does not have (cable 3 is taut at nominal).
        let mut flipped = pool(vec![0, 1], 0.25, x0);
        if let Values::BoolList(v) = &mut flipped[8].values {
            v[3] = true;
        }
        let e = refused(Kind::Pool, flipped);
        assert!(e.contains("row 0: slack does not match"), "{e}");
    }

    #[test]
    fn the_digest_sees_every_value_and_ignores_null_slots() {
        let s = six_bar();
        let table = |cols| Table::new(Kind::Openings, &s, cols).unwrap();
        let d = two_openings(&s).digest();
        assert!(d.starts_with("sha256:") && d.len() == 7 + 64, "{d}");
        // What a null row's slot holds does not count.
        let mut cols = openings(vec![true, false], Some(vec![true, false]));
        cols[4].values = Values::U64(vec![7, 99]);
        assert_eq!(table(cols).digest(), d);
        // One bit of any value does.
        for k in 0..6 {
            let mut cols = openings(vec![true, false], Some(vec![true, false]));
            match &mut cols[k].values {
                Values::U64(v) => v[0] ^= 1 << 20, // stays unique
                Values::F64(v) | Values::F64List(v) => v[0] = f64::from_bits(v[0].to_bits() ^ 1),
                Values::Bool(_) => {
                    cols[3].values = Values::Bool(vec![true, true]);
                    cols[4].valid = Some(vec![true, true]);
                    cols[5].valid = Some(vec![true, true]);
                }
                _ => unreachable!(),
            }
            assert_ne!(table(cols).digest(), d, "column {k}");
        }
    }

    #[test]
    fn verify_names_counts_and_digest_and_seal_repairs_them() {
        let s = six_bar();
        let t = two_openings(&s);
        let mut meta = json!({"schema_version": 1, "kind": "openings", "counts": {}});
        seal(&mut meta, &t);
        assert_eq!(meta["schema_version"], json!(SCHEMA_VERSION));
        assert!(verify(&meta, &t).is_ok());
        let mut bad = meta.clone();
        bad["counts"]["fitted"] = json!(2);
        let e = verify(&bad, &t).unwrap_err();
        assert!(
            e.contains("counts.fitted is 2 in the metadata but the rows have 1"),
            "{e}"
        );
        let mut bad = meta.clone();
        bad["digest"] = json!("sha256:00");
        assert!(verify(&bad, &t).unwrap_err().contains("digest"));
        // Version 1 labels carry no digest.
        bad["schema_version"] = json!(1);
        assert!(verify(&bad, &t).is_ok());
    }
}
