//! The dataset jobs, written once for `tensegrity-gen` and the Python package: a pool job,
//! a direct-fitting (openings) job and an inverse-fitting job.
//!
//! Each takes its settings, the shard, the thread count and a progress callback; does the
//! chunking, the shard arithmetic and the metadata; and returns the table with its
//! metadata sealed from it (counts, content digest). The CLI writes it with the arrow
//! writer ([`super::parquet`]); the bindings hand its columns to polars.

use super::labels::{
    check_clearance, inverse_openings, label_openings, sample_authors_openings, sample_openings,
    Cursor, InverseData, InverseMethod, OpeningsData, OpeningsSettings, Sampling,
};
use super::metadata::{inverse_metadata, openings_metadata, pool_metadata};
use super::pool::{check_pool_arrays, generate_pool, PoolData, PoolSettings};
use super::shard::{checked_range, Shard};
use super::table::{self, Table};
use crate::error::{InputError, Result};
use crate::fitting::check_openings;
use crate::structure::Structure;
use serde_json::Value;
use std::ops::{ControlFlow, Range};

/// Items per progress step of pool and inverse jobs.
pub const CHUNK: usize = 2048;

/// Openings per labelling call: every call prepares the pool once (minimum widths of all
/// usable configurations), so labelling goes in at most four steps, of at most 2^20
/// openings so that a huge job never allocates all of them at once.
pub fn label_chunk(count: usize) -> usize {
    CHUNK.max(count.div_ceil(4).min(1 << 20))
}

/// Called after every chunk with `(done, total)`, the items of this run (this shard) done
/// so far and in all; `Break` stops the job (Ctrl-C in Python).
pub type Progress<'a> = dyn FnMut(usize, usize) -> ControlFlow<()> + 'a;

/// What a job made: its table and the metadata sealed from it ([`table::seal`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    pub table: Table,
    pub metadata: Value,
}

impl Dataset {
    fn sealed(table: Table, mut metadata: Value) -> Self {
        table::seal(&mut metadata, &table);
        Self { table, metadata }
    }
}

/// Runs `step` over `range` in chunks of `chunk`, reporting progress after each; `false`
/// when the progress callback stopped it.
fn chunked(
    range: Range<usize>,
    chunk: usize,
    progress: &mut Progress<'_>,
    mut step: impl FnMut(Range<usize>) -> Result<()>,
) -> Result<bool> {
    let total = range.len();
    let mut lo = range.start;
    while lo < range.end {
        let hi = (lo + chunk).min(range.end);
        step(lo..hi)?;
        if progress(hi - range.start, total).is_break() {
            return Ok(false);
        }
        lo = hi;
    }
    Ok(true)
}

/// Samples and solves shard `shard` of the pool job `settings` (the whole job for `None`).
/// `None` when `progress` stopped it or `settings.solver.cancel` was set.
pub fn pool_job(
    structure: &Structure,
    settings: &PoolSettings,
    shard: Option<Shard>,
    threads: usize,
    progress: &mut Progress<'_>,
) -> Result<Option<Dataset>> {
    settings.check(structure)?;
    let range = checked_range(settings.count, shard)?;
    let cancel = &settings.solver.cancel;
    // A cancelled chunk holds unfinished solves: never hand it back.
    let mut report = |done, total| match cancel.is_cancelled() {
        true => ControlFlow::Break(()),
        false => progress(done, total),
    };
    let mut data = PoolData {
        keep_slack: settings.keep_slack,
        ..PoolData::default()
    };
    let finished = chunked(range, CHUNK, &mut report, |r| {
        let (spread, seed) = (settings.spread, settings.seed);
        data.extend(generate_pool(
            structure,
            spread,
            seed,
            r,
            &settings.solver,
            threads,
        )?);
        Ok(())
    })?;
    if !finished {
        return Ok(None);
    }
    let meta = pool_metadata(structure, settings, shard);
    Ok(Some(Dataset::sealed(data.table(structure)?, meta)))
}

/// Direct fitting: shard `shard` of the openings job `settings` labelled against `pool`,
/// whose metadata `pool_meta` the labels' metadata names. `None` when `progress` stopped it.
pub fn openings_job(
    structure: &Structure,
    pool: &PoolData,
    pool_meta: &Value,
    settings: &OpeningsSettings,
    shard: Option<Shard>,
    threads: usize,
    progress: &mut Progress<'_>,
) -> Result<Option<Dataset>> {
    check_clearance(settings.clearance)?;
    let range = match &settings.sampling {
        Sampling::Given { directions, widths } => {
            // Checked whole before chunks slice them; labelling normalises each chunk.
            check_openings(directions, widths)?;
            if widths.is_empty() {
                return Err(InputError::new(
                    "directions",
                    "no openings to label (K = 0)",
                ));
            }
            if shard.is_some() {
                return Err(InputError::new(
                    "shard",
                    "does not apply to given openings (directions, widths)",
                ));
            }
            0..widths.len()
        }
        sampled => checked_range(sampled.count(), shard)?,
    };
    let usable = pool.usable();
    check_pool_arrays(
        structure,
        Some(&pool.rest_lengths),
        &pool.positions,
        &usable,
    )?;
    let mut data = OpeningsData::default();
    let (mut cursor, mut first) = (Cursor::default(), None);
    let chunk = label_chunk(range.len());
    let finished = chunked(range, chunk, progress, |r| {
        let (directions, widths) = match &settings.sampling {
            Sampling::Given { directions, widths } => (
                directions[3 * r.start..3 * r.end].to_vec(),
                widths[r.clone()].to_vec(),
            ),
            Sampling::Tight { .. } => sample_openings(
                structure,
                &pool.positions,
                &usable,
                settings.seed,
                r.clone(),
                threads,
            )?,
            Sampling::Authors { authors, .. } => {
                let part = sample_authors_openings(
                    structure,
                    &pool.positions,
                    &usable,
                    settings.seed,
                    authors,
                    settings.clearance,
                    cursor,
                    r.clone(),
                    threads,
                )?;
                first.get_or_insert(part.start);
                cursor = part.cursor;
                (part.directions, part.widths)
            }
        };
        let (directions, labels) = label_openings(
            structure,
            &pool.rest_lengths,
            &pool.positions,
            &usable,
            &directions,
            &widths,
            settings.criterion,
            settings.clearance,
            threads,
        )?;
        data.opening_id.extend(r.map(|i| i as u64));
        data.directions.extend(directions);
        data.widths.extend(widths);
        for label in labels {
            data.sample_id
                .push(label.map(|(row, _)| pool.sample_id[row]));
            data.label_width.push(label.map(|(_, w)| w));
        }
        Ok(())
    })?;
    if !finished {
        return Ok(None);
    }
    let candidates = first.unwrap_or(0)..cursor.candidate;
    let meta = openings_metadata(structure, pool_meta, settings, shard, candidates);
    Ok(Some(Dataset::sealed(data.table(structure)?, meta)))
}

/// Inverse fitting: each usable configuration of `pool` with its tightest opening by
/// `method`. `None` when `progress` stopped it.
pub fn inverse_job(
    structure: &Structure,
    pool: &PoolData,
    pool_meta: &Value,
    method: InverseMethod,
    threads: usize,
    progress: &mut Progress<'_>,
) -> Result<Option<Dataset>> {
    let usable = pool.usable();
    check_pool_arrays(structure, None, &pool.positions, &usable)?;
    let rows: Vec<usize> = (0..pool.len()).filter(|&b| usable[b]).collect();
    let dof = structure.dof();
    let mut data = InverseData {
        method: method.as_str().to_string(),
        ..InverseData::default()
    };
    let finished = chunked(0..rows.len(), CHUNK, progress, |r| {
        let x: Vec<f64> = rows[r.clone()]
            .iter()
            .flat_map(|&b| pool.positions[b * dof..(b + 1) * dof].iter().copied())
            .collect();
        let (directions, widths) = inverse_openings(structure, &x, method, threads)?;
        data.sample_id
            .extend(rows[r].iter().map(|&b| pool.sample_id[b]));
        data.directions.extend(directions);
        data.widths.extend(widths);
        Ok(())
    })?;
    if !finished {
        return Ok(None);
    }
    let meta = inverse_metadata(structure, pool_meta, method);
    Ok(Some(Dataset::sealed(data.table(structure)?, meta)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::batch::Cancel;
    use crate::dataset::labels::{AuthorsSettings, Distribution};
    use crate::equilibrium::SolverSettings;
    use crate::fitting::Criterion;
    use crate::presets::six_bar;

    fn quiet() -> impl FnMut(usize, usize) -> ControlFlow<()> {
        |_, _| ControlFlow::Continue(())
    }

    fn pool_settings(count: usize) -> PoolSettings {
        PoolSettings {
            spread: 0.05,
            seed: 3,
            count,
            solver: SolverSettings::default(),
            keep_slack: false,
        }
    }

    /// A whole pool job of `count` samples: `(structure, pool, its sealed metadata)`.
    fn pool(count: usize) -> (Structure, PoolData, Value) {
        let s = six_bar();
        let job = pool_job(&s, &pool_settings(count), None, 2, &mut quiet());
        let Dataset { table, metadata } = job.unwrap().unwrap();
        (s, PoolData::from_table(table, false).unwrap(), metadata)
    }

    /// The rows of tables joined in order, as one table of their kind.
    fn joined(structure: &Structure, parts: Vec<Dataset>) -> Table {
        let mut columns: Vec<table::Column> = Vec::new();
        for part in parts {
            for (k, c) in part.table.into_columns().into_iter().enumerate() {
                if k == columns.len() {
                    columns.push(c);
                    continue;
                }
                let into = &mut columns[k];
                match (&mut into.values, c.values) {
                    (table::Values::U64(a), table::Values::U64(b)) => a.extend(b),
                    (table::Values::U32(a), table::Values::U32(b)) => a.extend(b),
                    (table::Values::F64(a), table::Values::F64(b)) => a.extend(b),
                    (table::Values::F64List(a), table::Values::F64List(b)) => a.extend(b),
                    (table::Values::Bool(a), table::Values::Bool(b)) => a.extend(b),
                    (table::Values::Str(a), table::Values::Str(b)) => a.extend(b),
                    _ => panic!("column {k} changed type"),
                }
                match (&mut into.valid, c.valid) {
                    (Some(a), Some(b)) => a.extend(b),
                    (None, None) => {}
                    _ => panic!("column {k}: validity flags on some parts only"),
                }
            }
        }
        let kind = table::Kind::Openings;
        Table::new(kind, structure, columns).unwrap()
    }

    #[test]
    fn pool_jobs_report_progress_seal_their_metadata_and_shard() {
        let s = six_bar();
        let settings = pool_settings(2 * CHUNK + 5);
        let mut seen = Vec::new();
        let mut record = |done, total| {
            seen.push((done, total));
            ControlFlow::Continue(())
        };
        let whole = pool_job(&s, &settings, None, 2, &mut record)
            .unwrap()
            .unwrap();
        let total = settings.count;
        assert_eq!(seen, [(CHUNK, total), (2 * CHUNK, total), (total, total)]);
        assert_eq!(whole.metadata["digest"], whole.table.digest());
        assert_eq!(whole.metadata["counts"], whole.table.counts(false));
        assert_eq!(whole.metadata["sampling"]["stop"], total);
        // Shards solve the same samples: their rows are the whole job's, in order.
        let data = PoolData::from_table(whole.table, false).unwrap();
        let mut rows = PoolData::default();
        for index in 0..3 {
            let shard = Some(Shard { index, count: 3 });
            let part = pool_job(&s, &settings, shard, 1, &mut quiet())
                .unwrap()
                .unwrap();
            assert_eq!(part.metadata["sampling"]["shard"], format!("{index}/3"));
            rows.extend(PoolData::from_table(part.table, false).unwrap());
        }
        assert_eq!(rows, data);
    }

    #[test]
    fn jobs_stop_when_asked_and_name_bad_input() {
        let s = six_bar();
        let settings = pool_settings(3 * CHUNK);
        let mut calls = 0;
        let mut stop_first = |_, _| {
            calls += 1;
            ControlFlow::Break(())
        };
        assert_eq!(pool_job(&s, &settings, None, 2, &mut stop_first), Ok(None));
        assert_eq!(calls, 1, "a stopped job runs no further chunk");
        // A cancelled solve stops the job even when the callback would go on.
        let cancel = Cancel::new();
        cancel.cancel();
        let cancelled = PoolSettings {
            solver: SolverSettings {
                cancel,
                ..SolverSettings::default()
            },
            ..settings.clone()
        };
        assert_eq!(pool_job(&s, &cancelled, None, 2, &mut quiet()), Ok(None));
        let empty = pool_job(&s, &pool_settings(0), None, 1, &mut quiet());
        assert_eq!(empty.unwrap_err().argument, "count");
        let shard = Some(Shard { index: 0, count: 5 });
        let e = pool_job(&s, &pool_settings(3), shard, 1, &mut quiet()).unwrap_err();
        assert_eq!(e.to_string(), "shard: \"0/5\" of a job of 3 is empty");
        let bad = PoolSettings {
            spread: -1.0,
            ..settings
        };
        let e = pool_job(&s, &bad, None, 1, &mut quiet()).unwrap_err();
        assert_eq!(e.argument, "spread");
    }

    fn openings(sampling: Sampling) -> OpeningsSettings {
        OpeningsSettings {
            sampling,
            seed: 7,
            criterion: Criterion::RestLengths,
            clearance: 0.05,
        }
    }

    #[test]
    fn openings_jobs_label_given_openings_as_one_call_does() {
        let (s, pool, meta) = pool(60);
        let k = 2 * CHUNK + 3;
        let (raw, _) = crate::dataset::labels::draw_openings(1, 99, 0..k as u64);
        let widths: Vec<f64> = (0..k).map(|i| 0.38 + 0.1 * (i % 7) as f64 / 7.0).collect();
        let given = openings(Sampling::Given {
            directions: raw.iter().map(|a| 2.0 * a).collect(),
            widths: widths.clone(),
        });
        let job = openings_job(&s, &pool, &meta, &given, None, 2, &mut quiet());
        let job = job.unwrap().unwrap();
        let usable = pool.usable();
        let (unit, labels) = label_openings(
            &s,
            &pool.rest_lengths,
            &pool.positions,
            &usable,
            &raw,
            &widths,
            Criterion::RestLengths,
            0.05,
            1,
        )
        .unwrap();
        let expected = OpeningsData {
            opening_id: (0..k as u64).collect(),
            directions: unit,
            widths,
            sample_id: labels
                .iter()
                .map(|l| l.map(|(b, _)| pool.sample_id[b]))
                .collect(),
            label_width: labels.iter().map(|l| l.map(|(_, w)| w)).collect(),
        };
        assert_eq!(job.table, expected.table(&s).unwrap());
        assert!(expected.sample_id.iter().any(Option::is_some));
        assert!(expected.sample_id.iter().any(Option::is_none));
        assert_eq!(job.metadata["sampling"]["distribution"], "given");
        assert_eq!(job.metadata["pool"]["digest"], meta["digest"]);
        assert_eq!(job.metadata["digest"], job.table.digest());
        // Given openings have no shards and must not be empty.
        let shard = Some(Shard { index: 0, count: 2 });
        let e = openings_job(&s, &pool, &meta, &given, shard, 1, &mut quiet()).unwrap_err();
        assert_eq!(e.argument, "shard");
        let none = openings(Sampling::Given {
            directions: vec![],
            widths: vec![],
        });
        let e = openings_job(&s, &pool, &meta, &none, None, 1, &mut quiet()).unwrap_err();
        assert_eq!(e.to_string(), "directions: no openings to label (K = 0)");
    }

    #[test]
    fn sampled_openings_jobs_concatenate_over_shards() {
        let (s, pool, meta) = pool(40);
        let authors = AuthorsSettings::new(300, Some((0.3, 0.9)), None).unwrap();
        for sampling in [
            Sampling::Tight { count: 300 },
            Sampling::Authors {
                count: 300,
                authors,
            },
        ] {
            let settings = openings(sampling);
            let whole = openings_job(&s, &pool, &meta, &settings, None, 2, &mut quiet());
            let whole = whole.unwrap().unwrap();
            let parts: Vec<Dataset> = (0..3)
                .map(|index| {
                    let shard = Some(Shard { index, count: 3 });
                    let job = openings_job(&s, &pool, &meta, &settings, shard, 1, &mut quiet());
                    job.unwrap().unwrap()
                })
                .collect();
            let sampling = &whole.metadata["sampling"];
            if sampling["distribution"] == Distribution::Authors.as_str() {
                // The shards' candidate ranges tile the whole job's.
                assert_eq!(parts[0].metadata["sampling"]["candidate_start"], 0);
                for pair in parts.windows(2) {
                    let (a, b) = (&pair[0].metadata["sampling"], &pair[1].metadata["sampling"]);
                    assert_eq!(a["candidate_stop"], b["candidate_start"]);
                }
                let last = &parts[2].metadata["sampling"]["candidate_stop"];
                assert_eq!(last, &sampling["candidate_stop"]);
                assert_eq!(whole.metadata["counts"]["unfitted"], 0);
            }
            assert_eq!(joined(&s, parts), whole.table);
        }
    }

    #[test]
    fn inverse_jobs_cover_the_usable_configurations() {
        let (s, mut pool, meta) = pool(CHUNK + 10);
        pool.stable[3] = false;
        let job = inverse_job(&s, &pool, &meta, InverseMethod::Svd, 2, &mut quiet());
        let job = job.unwrap().unwrap();
        let data = job.table.into_columns();
        let ids: Vec<u64> = (0..pool.len() as u64).filter(|&i| i != 3).collect();
        assert_eq!(data[0].values, table::Values::U64(ids));
        let dof = s.dof();
        let x = &pool.positions[4 * dof..5 * dof];
        let (_, w) = inverse_openings(&s, x, InverseMethod::Svd, 1).unwrap();
        match &data[2].values {
            table::Values::F64(widths) => assert_eq!(widths[3], w[0]),
            other => panic!("widths are {other:?}"),
        }
        assert_eq!(job.metadata["sampling"]["method"], "svd");
    }
}
