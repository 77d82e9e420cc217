//! The provenance metadata of dataset files: what made them, checked when they are read.

use super::labels::{Distribution, InverseMethod, OpeningsSettings, Sampling};
use super::pool::PoolSettings;
use super::shard::{job_range, Shard};
use super::{METADATA_KEY, READABLE_SCHEMA_VERSIONS, SCHEMA_VERSION};
use crate::error::{check_finite, InputError, Result};
use crate::structure::{MemberKind, Structure};
use serde_json::{json, Value};
use std::ops::Range;

/// The structure as stored in metadata: enough to rebuild it and to compare with another.
pub fn structure_json(structure: &Structure) -> Value {
    let members = structure.members();
    let mut value = json!({
        "num_nodes": structure.num_nodes(),
        "members": members.iter().map(|m| m.nodes.to_vec()).collect::<Vec<_>>(),
        "is_rod": members.iter().map(|m| m.kind == MemberKind::Rod).collect::<Vec<_>>(),
        "stiffness": members.iter().map(|m| m.stiffness).collect::<Vec<_>>(),
        "rest_lengths": structure.rest_lengths(),
        "actuated": members.iter().map(|m| m.actuated).collect::<Vec<_>>(),
        "nominal_positions": structure.nominal_positions(),
        "cable_law": structure.cable_law().as_str(),
    });
    // Rules other than the defaults only: files of default structures keep their bytes.
    if !structure.default_rules() {
        let (lo, hi) = structure.actuator_limits();
        value["rod_radius"] = json!(structure.rod_radius());
        value["actuator_limits"] = json!([
            lo,
            if hi.is_finite() {
                json!(hi)
            } else {
                Value::Null
            }
        ]);
    }
    value
}

fn common_metadata(kind: &str, structure: &Structure) -> serde_json::Map<String, Value> {
    let mut map = serde_json::Map::new();
    map.insert("schema_version".into(), json!(SCHEMA_VERSION));
    map.insert("kind".into(), json!(kind));
    map.insert("package".into(), json!("tensegrity_rs"));
    map.insert("version".into(), json!(env!("CARGO_PKG_VERSION")));
    map.insert("structure".into(), structure_json(structure));
    map
}

/// The metadata of a pool file made by `settings` (shard `shard` of the job), without its
/// content fields: writing a file seals it ([`super::table::seal`]: counts, digest).
pub fn pool_metadata(
    structure: &Structure,
    settings: &PoolSettings,
    shard: Option<Shard>,
) -> Value {
    let range = job_range(settings.count, shard);
    let mut map = common_metadata("pool", structure);
    map.insert(
        "sampling".into(),
        json!({
            "distribution": "uniform in nominal +/- spread, actuated members only",
            "spread": settings.spread,
            "seed": settings.seed,
            "count": settings.count,
            "shard": shard.map(|s| s.spec()),
            "start": range.start,
            "stop": range.end,
        }),
    );
    // Written by every pool since schema version 3 (older ones kept slack samples usable).
    map.insert("keep_slack".into(), json!(settings.keep_slack));
    map.insert(
        "solver".into(),
        json!({
            "tol": settings.solver.tol,
            "max_iter": settings.solver.max_iter,
            "method": settings.solver.method.as_str(),
            "start": "nominal",
            "frame": "body",
        }),
    );
    Value::Object(map)
}

/// The identity of a pool, copied into the labels made from it.
fn pool_identity(pool_meta: &Value) -> Value {
    json!({
        "digest": pool_meta["digest"],
        "samples": pool_meta["counts"]["samples"],
        "usable": pool_meta["counts"]["usable"],
        "keep_slack": super::table::keep_slack(pool_meta),
        "sampling": pool_meta["sampling"],
        "solver": pool_meta["solver"],
    })
}

/// The metadata of a direct-fitting openings file made by `settings` (shard `shard` of the
/// job) from the pool `pool_meta`, without its content fields ([`super::table::seal`]).
/// `candidates` is the range of candidates the authors' openings of this file were drawn
/// from ([`super::labels::AuthorsOpenings::start`] to the last cursor); the other samplings
/// draw no candidates and ignore it.
pub fn openings_metadata(
    structure: &Structure,
    pool_meta: &Value,
    settings: &OpeningsSettings,
    shard: Option<Shard>,
    candidates: Range<u64>,
) -> Value {
    let count = settings.sampling.count();
    let range = job_range(count, shard);
    let mut map = common_metadata("openings", structure);
    let sampled = |name: &str, description: &str| {
        json!({
            "distribution": name,
            "description": description,
            "seed": settings.seed,
            "count": count,
            "shard": shard.map(|s| s.spec()),
            "start": range.start,
            "stop": range.end,
        })
    };
    let sampling = match &settings.sampling {
        Sampling::Given { .. } => json!({
            "distribution": "given",
            "description": "given by the caller",
            "count": count,
        }),
        Sampling::Tight { .. } => sampled(
            Distribution::Tight.as_str(),
            "directions uniform on the sphere; widths uniform between the narrowest width \
             of any usable pool configuration along the direction and the nominal \
             configuration's width along it",
        ),
        Sampling::Authors { authors, .. } => {
            let mut v = sampled(
                Distribution::Authors.as_str(),
                "the paper's authors' distribution: directions uniform on the sphere; \
                 widths uniform in width_range; a candidate is kept only when some usable \
                 pool configuration fits it at the labelling limit (narrowest width along \
                 the direction <= (1 - clearance) width), and the job's openings are its \
                 first count kept candidates",
            );
            let (lo, hi) = authors.width_range;
            v["width_range"] = json!([lo, hi]);
            v["max_draws"] = json!(authors.max_draws);
            v["drawn"] = json!(candidates.end.saturating_sub(candidates.start));
            v["candidate_start"] = json!(candidates.start);
            v["candidate_stop"] = json!(candidates.end);
            v
        }
    };
    map.insert("sampling".into(), sampling);
    map.insert(
        "labelling".into(),
        json!({
            "criterion": settings.criterion.as_str(),
            "clearance": settings.clearance,
        }),
    );
    map.insert("solver".into(), pool_meta["solver"].clone());
    map.insert("pool".into(), pool_identity(pool_meta));
    Value::Object(map)
}

/// The metadata of an inverse-fitting file made from the pool `pool_meta`, without its
/// content fields ([`super::table::seal`]).
pub fn inverse_metadata(structure: &Structure, pool_meta: &Value, method: InverseMethod) -> Value {
    let mut map = common_metadata("inverse", structure);
    map.insert("sampling".into(), json!({"method": method.as_str()}));
    map.insert("solver".into(), pool_meta["solver"].clone());
    map.insert("pool".into(), pool_identity(pool_meta));
    Value::Object(map)
}

/// Checks that a labels file's metadata names the pool whose metadata is `pool_meta`.
pub fn check_pool_identity(argument: &str, labels_meta: &Value, pool_meta: &Value) -> Result<()> {
    let (want, got) = (&pool_meta["digest"], &labels_meta["pool"]["digest"]);
    if want != got {
        return Err(InputError::new(
            argument,
            format!("was made from the pool with digest {got}, not this pool (digest {want})"),
        ));
    }
    Ok(())
}

/// Reads a metadata JSON text and checks its schema version, kind and structure.
///
/// `argument` names what is being read and `file` where it came from, for the message.
pub fn parse_metadata(
    argument: &str,
    file: &str,
    text: &str,
    kind: &str,
    structure: Option<&Structure>,
) -> Result<Value> {
    let fail = |problem: String| InputError::new(argument, format!("{file}: {problem}"));
    let meta: Value = serde_json::from_str(text).map_err(|e| {
        fail(format!(
            "the {METADATA_KEY:?} metadata is not valid JSON ({e})"
        ))
    })?;
    let version = meta["schema_version"].as_u64();
    if !version.is_some_and(|v| READABLE_SCHEMA_VERSIONS.contains(&v)) {
        return Err(fail(format!(
            "has schema_version {}, this version of tensegrity_rs reads {:?}",
            meta["schema_version"], READABLE_SCHEMA_VERSIONS
        )));
    }
    if meta["kind"].as_str() != Some(kind) {
        return Err(fail(format!(
            "is a {} file, expected a {kind:?} file",
            meta["kind"]
        )));
    }
    let stored = structure_from_json(&meta["structure"]).map_err(|e| fail(e.to_string()))?;
    if let Some(field) = structure.and_then(|s| s.difference(&stored)) {
        return Err(fail(format!(
            "was made for another structure (its {field:?} differs from the given structure's)"
        )));
    }
    Ok(meta)
}

/// Rebuilds the structure stored in metadata, its nominal positions kept bit for bit (so
/// that widths along nominal are the same as with the structure that made the file). The
/// member columns are those of a structure file (`structure_file::members_from_json`).
pub fn structure_from_json(v: &Value) -> Result<Structure> {
    let bad = |what: &str| {
        InputError::new(
            "structure",
            format!("metadata field {what:?} is missing or malformed"),
        )
    };
    let Value::Object(object) = v else {
        return Err(bad("structure"));
    };
    let located = |e: InputError| InputError::new(format!("structure.{}", e.argument), e.problem);
    let members = crate::structure_file::members_from_json(object).map_err(located)?;
    let num_nodes = v["num_nodes"].as_u64().ok_or_else(|| bad("num_nodes"))? as usize;
    let nominal = v["nominal_positions"]
        .as_array()
        .and_then(|xs| xs.iter().map(Value::as_f64).collect::<Option<Vec<f64>>>())
        .ok_or_else(|| bad("nominal_positions"))?;
    check_finite("structure.nominal_positions", &nominal)?;
    let law = crate::structure_file::cable_law_from_json(object).map_err(located)?;
    let structure = Structure::with_nominal(num_nodes, members, &nominal)?;
    let structure = crate::structure_file::with_law(structure, law).map_err(located)?;
    crate::structure_file::with_rules_from_json(&structure, object).map_err(located)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::pool::generate_pool;
    use crate::dataset::table;
    use crate::equilibrium::SolverSettings;
    use crate::presets::six_bar;

    #[test]
    fn metadata_round_trips_and_mismatches_are_named() {
        let s = six_bar();
        let settings = SolverSettings::default();
        let pool = generate_pool(&s, 0.05, 1, 0..4, &settings, 1).unwrap();
        let job = PoolSettings {
            spread: 0.05,
            seed: 1,
            count: 8,
            solver: settings,
            keep_slack: false,
        };
        let table = pool.table(&s).unwrap();
        let mut meta = pool_metadata(&s, &job, Some(Shard { index: 0, count: 2 }));
        table::seal(&mut meta, &table);
        let text = meta.to_string();
        let meta = parse_metadata("pool", "p.parquet", &text, "pool", Some(&s)).unwrap();
        assert_eq!(meta["sampling"]["shard"], "0/2");
        assert_eq!(meta["digest"], json!(table.digest()));
        assert_eq!(meta["counts"]["samples"], 4);
        table::verify(&meta, &table).unwrap();
        let rebuilt = structure_from_json(&meta["structure"]).unwrap();
        assert_eq!(structure_json(&rebuilt), structure_json(&s));

        let e = parse_metadata("pool", "p.parquet", &text, "openings", Some(&s)).unwrap_err();
        assert!(e.problem.contains("p.parquet") && e.problem.contains("openings"));
        let other = s.with_actuated(&[true; 30]).unwrap();
        let e = parse_metadata("pool", "p.parquet", &text, "pool", Some(&other)).unwrap_err();
        assert!(e.problem.contains("actuated"), "{e}");
        let v1 = text.replace("\"schema_version\":3", "\"schema_version\":1");
        parse_metadata("pool", "p.parquet", &v1, "pool", None).unwrap();
        let v4 = text.replace("\"schema_version\":3", "\"schema_version\":4");
        let e = parse_metadata("pool", "p.parquet", &v4, "pool", None).unwrap_err();
        assert!(e.problem.contains("schema_version 4, this version"), "{e}");
        let e = parse_metadata("pool", "p.parquet", "{not json", "pool", None).unwrap_err();
        assert!(e.problem.contains("not valid JSON"));
    }
}
