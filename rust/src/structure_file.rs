//! Structure files (`docs/structure-file.md`) and structure specs (`six-bar`, `prism:P`,
//! a path): the one reader and writer that `tensegrity-gen` and the Python package share.
//!
//! A file is a JSON object holding the arguments of the Python constructor `Structure`:
//! `members` (m node pairs, 0-based), `is_rod`, `stiffness`, `rest_lengths`, `actuated`
//! (m values each) and either `initial_guess` (n rows of x, y, z: the nominal equilibrium
//! is solved from it) or `nominal_positions` (the centred nominal equilibrium itself,
//! verified and kept bit for bit: what [`write`] stores). Every error names the file and
//! the field.

use crate::dataset::files;
use crate::equilibrium::nominal_equilibrium;
use crate::error::{InputError, Result};
use crate::structure::{CableLaw, Member, MemberKind, Structure};
use serde::de::{Deserialize, Deserializer, MapAccess, Visitor};
use serde_json::{Map, Value};
use std::fmt;
use std::io::Write;
use std::path::Path;

/// The value of the `format` field, and the version this reader reads and writes.
pub const FORMAT: &str = "tensegrity_rs.structure";
pub const VERSION: u64 = 2;
/// Versions this reads: 1 (no validity rules, linear cables: the defaults) and 2
/// (`rod_radius`, `actuator_limits`, `cable_law`).
pub const READS: [u64; 2] = [1, 2];

const FIELDS: [&str; 13] = [
    "format",
    "version",
    "description",
    "members",
    "is_rod",
    "stiffness",
    "rest_lengths",
    "actuated",
    "initial_guess",
    "nominal_positions",
    "cable_law",
    "rod_radius",
    "actuator_limits",
];

/// A structure by spec: `six-bar`, `prism:P` (3 <= P <= MAX_PRISM_STRUTS) or the path of
/// a structure file. `argument` names the option in errors.
pub fn from_spec(argument: &str, spec: &str) -> Result<Structure> {
    if spec == "six-bar" {
        return Ok(crate::presets::six_bar());
    }
    if let Some(p) = spec.strip_prefix("prism:") {
        let p = p.parse::<usize>().map_err(|_| {
            InputError::new(
                argument,
                format!("{spec:?}: P of prism:P must be an integer"),
            )
        })?;
        return crate::presets::prism(p)
            .map_err(|e| InputError::new(argument, format!("{spec}: {}", e.problem)));
    }
    let path = Path::new(spec);
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mat"))
    {
        return Err(InputError::new(
            argument,
            format!(
                "{spec}: MATLAB robot files are read by the Python package; convert it with \
                 `tensegrity structure {spec} --write ROBOT.json`"
            ),
        ));
    }
    if !path.exists() {
        return Err(InputError::new(
            argument,
            format!("{spec:?} is not six-bar, prism:P or an existing structure file"),
        ));
    }
    read(path)
}

/// Reads a structure file.
pub fn read(path: &Path) -> Result<Structure> {
    files::check_regular_file("structure", path)?;
    let text = std::fs::read_to_string(path)
        .map_err(|e| files::io_error("structure", path, "cannot be read", e))?;
    parse(&text, &path.display().to_string())
}

/// Parses the text of a structure file; `source` (the file's name) starts every error.
pub fn parse(text: &str, source: &str) -> Result<Structure> {
    let fail =
        |field: &str, problem: String| InputError::new(format!("{source}: {field}"), problem);
    let Fields(fields) = serde_json::from_str(text).map_err(|e| {
        let what = if e.is_data() {
            "must hold a JSON object"
        } else {
            "is not valid JSON"
        };
        InputError::new(source, format!("{what} ({e})"))
    })?;
    let mut object = Map::new();
    for (key, value) in fields {
        if object.insert(key.clone(), value).is_some() {
            return Err(fail(&key, "is given twice".into()));
        }
    }
    if let Some(key) = object.keys().find(|k| !FIELDS.contains(&k.as_str())) {
        return Err(fail(
            key,
            format!("unknown field (the fields: {})", FIELDS.join(", ")),
        ));
    }
    if object.get("format").and_then(Value::as_str) != Some(FORMAT) {
        return Err(fail("format", format!("must be \"{FORMAT}\"")));
    }
    let version = object.get("version").and_then(Value::as_u64);
    if !version.is_some_and(|v| READS.contains(&v)) {
        return Err(fail(
            "version",
            format!("must be 1 or {VERSION} (the versions this reads)"),
        ));
    }
    if version == Some(1) {
        if let Some(key) = ["rod_radius", "actuator_limits", "cable_law"]
            .into_iter()
            .find(|k| object.contains_key(*k))
        {
            return Err(fail(
                key,
                format!("needs version 2 (version 1 files have no {key})"),
            ));
        }
    }
    if object.get("description").is_some_and(|d| !d.is_string()) {
        return Err(fail("description", "must be a string".into()));
    }
    let located = |e: InputError| InputError::new(format!("{source}: {}", e.argument), e.problem);
    let members = members_from_json(&object).map_err(located)?;
    if !members.iter().any(|m| m.actuated) {
        return Err(fail(
            "actuated",
            "no member is actuated (a robot needs at least one)".into(),
        ));
    }
    let (key, solve) = match (object.get("initial_guess"), object.get("nominal_positions")) {
        (Some(_), None) => ("initial_guess", true),
        (None, Some(_)) => ("nominal_positions", false),
        _ => {
            return Err(fail(
                "initial_guess",
                "give exactly one of initial_guess (solved) and nominal_positions (kept)".into(),
            ))
        }
    };
    let rows = array(&object, key).map_err(located)?;
    let mut positions = Vec::with_capacity(3 * rows.len());
    for (i, row) in rows.iter().enumerate() {
        match row
            .as_array()
            .map(|r| r.iter().map(Value::as_f64).collect::<Option<Vec<_>>>())
        {
            Some(Some(xyz)) if xyz.len() == 3 => positions.extend(xyz),
            _ => {
                return Err(fail(
                    &format!("{key}[{i}]"),
                    "must be [x, y, z] (numbers)".into(),
                ))
            }
        }
    }
    let law = cable_law_from_json(&object).map_err(located)?;
    let built = if solve {
        nominal_equilibrium(rows.len(), members, &positions)
    } else {
        Structure::with_nominal(rows.len(), members, &positions)
    };
    let built = built.and_then(|s| with_law(s, law));
    // The node count is the number of position rows: the file has no num_nodes field.
    let built = built.map_err(|e| match e.argument.as_str() {
        "num_nodes" => fail(key, e.problem),
        _ => located(e),
    })?;
    with_rules_from_json(&built, &object).map_err(located)
}

/// `structure` with the optional fields `rod_radius` (a number) and `actuator_limits`
/// (`[low, high]`) of a structure object applied (absent: the defaults); shared with the
/// structure in dataset metadata.
pub fn with_rules_from_json(
    structure: &Structure,
    object: &Map<String, Value>,
) -> Result<Structure> {
    let radius = match object.get("rod_radius") {
        None => None,
        Some(v) => Some(
            v.as_f64()
                .ok_or_else(|| InputError::new("rod_radius", "must be a number"))?,
        ),
    };
    let limits = match object.get("actuator_limits") {
        None => None,
        Some(v) => {
            // `null` as the upper limit: unbounded (JSON has no infinity).
            let pair = v.as_array().filter(|a| a.len() == 2).and_then(|a| {
                let hi = if a[1].is_null() {
                    Some(f64::INFINITY)
                } else {
                    a[1].as_f64()
                };
                Some((a[0].as_f64()?, hi?))
            });
            Some(pair.ok_or_else(|| {
                InputError::new(
                    "actuator_limits",
                    "must be [low, high] (numbers; high may be null)",
                )
            })?)
        }
    };
    structure.with_rules(radius, limits)
}

/// A JSON object's fields in file order, duplicates kept (a `Map` keeps the last silently).
struct Fields(Vec<(String, Value)>);

impl<'de> Deserialize<'de> for Fields {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> std::result::Result<Self, D::Error> {
        struct FieldsVisitor;
        impl<'de> Visitor<'de> for FieldsVisitor {
            type Value = Fields;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a JSON object")
            }
            fn visit_map<A: MapAccess<'de>>(
                self,
                mut map: A,
            ) -> std::result::Result<Fields, A::Error> {
                let mut fields = Vec::new();
                while let Some(entry) = map.next_entry::<String, Value>()? {
                    fields.push(entry);
                }
                Ok(Fields(fields))
            }
        }
        deserializer.deserialize_map(FieldsVisitor)
    }
}

/// The members of a structure object: the columns `members`, `is_rod`, `stiffness`,
/// `rest_lengths` and `actuated` (shared with the structure in dataset metadata).
pub fn members_from_json(object: &Map<String, Value>) -> Result<Vec<Member>> {
    let pairs = array(object, "members")?;
    let m = pairs.len();
    let column = |key: &str| -> Result<&Vec<Value>> {
        let values = array(object, key)?;
        if values.len() != m {
            return Err(InputError::new(
                key,
                format!("has {} values for {m} members", values.len()),
            ));
        }
        Ok(values)
    };
    let entry = |key: &str, k: usize, what: &str| InputError::new(format!("{key}[{k}]"), what);
    let (is_rod, stiffness) = (column("is_rod")?, column("stiffness")?);
    let (rest, actuated) = (column("rest_lengths")?, column("actuated")?);
    let mut members = Vec::with_capacity(m);
    for k in 0..m {
        let node = |a: usize| pairs[k].get(a).and_then(Value::as_u64).map(|x| x as usize);
        let nodes = match (pairs[k].as_array().map(Vec::len), node(0), node(1)) {
            (Some(2), Some(i), Some(j)) => [i, j],
            _ => return Err(entry("members", k, "must be a pair of node indices [i, j]")),
        };
        let flag = |key: &str, v: &Value| {
            v.as_bool()
                .ok_or_else(|| entry(key, k, "must be true or false"))
        };
        let number =
            |key: &str, v: &Value| v.as_f64().ok_or_else(|| entry(key, k, "must be a number"));
        members.push(Member::from_flags(
            nodes,
            flag("is_rod", &is_rod[k])?,
            number("stiffness", &stiffness[k])?,
            number("rest_lengths", &rest[k])?,
            flag("actuated", &actuated[k])?,
        ));
    }
    Ok(members)
}

/// The optional `cable_law` of a structure object (`"linear"`, the default when absent, or
/// `"tension_only"`), shared with the structure in dataset metadata.
pub fn cable_law_from_json(object: &Map<String, Value>) -> Result<CableLaw> {
    match object.get("cable_law") {
        None => Ok(CableLaw::Linear),
        Some(Value::String(name)) => name.parse(),
        Some(_) => Err(InputError::new(
            "cable_law",
            format!("must be one of {}", CableLaw::NAMES.join(", ")),
        )),
    }
}

/// `structure` under `law` (`Structure::with_cable_law` verifies the nominal under it).
pub fn with_law(structure: Structure, law: CableLaw) -> Result<Structure> {
    match law {
        CableLaw::Linear => Ok(structure),
        _ => structure.with_cable_law(law),
    }
}

fn array<'a>(object: &'a Map<String, Value>, key: &str) -> Result<&'a Vec<Value>> {
    match object.get(key) {
        Some(Value::Array(values)) => Ok(values),
        Some(_) => Err(InputError::new(key, "must be a list")),
        None => Err(InputError::new(key, "is missing")),
    }
}

/// The text of a structure file: one member per line, the nominal positions stored with
/// every bit (shortest round-trip decimals), so reading it gives an equal structure.
pub fn to_text(structure: &Structure) -> String {
    let number = |x: f64| Value::from(x).to_string();
    let list = |items: Vec<String>| format!("[{}]", items.join(", "));
    let members = structure.members();
    let column = |f: &dyn Fn(&Member) -> String| list(members.iter().map(f).collect());
    let rows: Vec<String> = structure
        .nominal_positions()
        .chunks(3)
        .map(|p| format!("    {}", list(p.iter().map(|&x| number(x)).collect())))
        .collect();
    let mut out = format!("{{\n  \"format\": \"{FORMAT}\",\n  \"version\": {VERSION},\n");
    out += &format!(
        "  \"members\": {},\n",
        column(&|m| format!("[{}, {}]", m.nodes[0], m.nodes[1]))
    );
    out += &format!(
        "  \"is_rod\": {},\n",
        column(&|m| (m.kind == MemberKind::Rod).to_string())
    );
    out += &format!("  \"stiffness\": {},\n", column(&|m| number(m.stiffness)));
    out += &format!(
        "  \"rest_lengths\": {},\n",
        column(&|m| number(m.rest_length))
    );
    out += &format!("  \"actuated\": {},\n", column(&|m| m.actuated.to_string()));
    // Only when not the default, so files of linear structures read as before.
    if structure.cable_law() != CableLaw::Linear {
        out += &format!("  \"cable_law\": \"{}\",\n", structure.cable_law());
    }
    let (lo, hi) = structure.actuator_limits();
    out += &format!("  \"rod_radius\": {},\n", number(structure.rod_radius()));
    // JSON has no infinity: an unbounded actuator is written as null.
    let high = if hi.is_finite() {
        number(hi)
    } else {
        "null".into()
    };
    out += &format!("  \"actuator_limits\": [{}, {high}],\n", number(lo));
    out += &format!(
        "  \"nominal_positions\": [\n{}\n  ]\n}}\n",
        rows.join(",\n")
    );
    out
}

/// Writes a structure file atomically (the dataset files' rules: exclusive unless
/// `overwrite`). A structure without actuated members is refused: it could not be read.
pub fn write(structure: &Structure, path: &Path, overwrite: bool) -> Result<()> {
    if structure.actuated_indices().is_empty() {
        return Err(InputError::new(
            "structure",
            "no member is actuated (a structure file needs at least one)",
        ));
    }
    files::check_destination("path", path, overwrite)?;
    files::write_atomic("path", path, overwrite, |mut file| {
        file.write_all(to_text(structure).as_bytes())
            .map_err(|e| files::io_error("path", path, "cannot write", e))?;
        Ok(file)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::presets::{prism, six_bar};

    fn three_prism_text(extra: &str) -> String {
        // The authors' three-prism (0-based): 9 actuated cables, then 3 rods.
        format!(
            r#"{{"format": "tensegrity_rs.structure", "version": 1,
              "members": [[0,1],[0,2],[0,3],[1,2],[1,4],[2,5],[3,4],[3,5],[4,5],[0,5],[1,3],[2,4]],
              "is_rod": [false,false,false,false,false,false,false,false,false,true,true,true],
              "stiffness": [10,10,10,10,10,10,10,10,10,100,100,100],
              "rest_lengths": [0.5,0.5,0.5,0.5,0.5,0.5,0.5,0.5,0.5,3,3,3],
              "actuated": [true,true,true,true,true,true,true,true,true,false,false,false],
              "initial_guess": [[0.866,0.5,0],[-0.866,0.5,0],[0,-1,0],
                                [1,0,1],[-0.5,-0.866,1],[-0.5,0.866,1]]{extra}}}"#
        )
    }

    #[test]
    fn written_files_read_back_equal_and_bit_for_bit() {
        for s in [
            six_bar(),
            prism(5).unwrap(),
            parse(&three_prism_text(""), "t").unwrap(),
        ] {
            let back = parse(&to_text(&s), "written").unwrap();
            assert_eq!(s.difference(&back), None);
            assert_eq!(s.nominal_positions(), back.nominal_positions());
        }
    }

    #[test]
    fn rules_round_trip_and_version_1_reads_with_the_defaults() {
        let v1 = parse(&three_prism_text(""), "t").unwrap();
        assert!(v1.default_rules());
        let ruled = v1
            .with_rules(Some(0.02), Some((0.3, f64::INFINITY)))
            .unwrap();
        let text = to_text(&ruled);
        assert!(
            text.contains("\"version\": 2") && text.contains("[0.3, null]"),
            "{text}"
        );
        let back = parse(&text, "written").unwrap();
        assert_eq!(ruled.difference(&back), None);
        assert_eq!(back.rod_radius(), 0.02);
        assert_eq!(v1.difference(&back), Some("rod_radius"));
        assert_ne!(v1.digest(), back.digest());
    }

    #[test]
    fn a_file_with_an_initial_guess_is_solved_to_a_stable_balanced_equilibrium() {
        let s = parse(&three_prism_text(""), "three_prism.json").unwrap();
        let x = s.nominal_positions();
        let mut g = vec![0.0; x.len()];
        crate::energy::energy_gradient(&s, x, &s.rest_lengths(), &mut g);
        assert!(
            g.iter().all(|v| v.abs() < 1e-8),
            "net node force at the solved nominal"
        );
        // Rods (3) come out shorter than their rest length: compressed, as rods are.
        for m in s.members().iter().filter(|m| m.kind == MemberKind::Rod) {
            let [i, j] = m.nodes;
            let l = (0..3)
                .map(|a| (x[3 * i + a] - x[3 * j + a]).powi(2))
                .sum::<f64>()
                .sqrt();
            assert!(l < m.rest_length, "rod length {l}");
        }
    }

    #[test]
    fn specs_name_presets_and_files() {
        assert_eq!(
            from_spec("s", "six-bar").unwrap().difference(&six_bar()),
            None
        );
        assert_eq!(
            from_spec("s", "prism:4")
                .unwrap()
                .difference(&prism(4).unwrap()),
            None
        );
        for bad in ["prism:x", "prism:2", "prism-3", "no/such.json", "robot.mat"] {
            let e = from_spec("structure", bad).unwrap_err();
            assert_eq!(e.argument, "structure", "{bad}: {e}");
        }
    }

    #[test]
    fn bad_files_name_the_file_and_the_field() {
        let good = three_prism_text("");
        // A square of four cables: a mechanism, with no stable equilibrium anywhere.
        let mechanism = format!(
            r#"{{"format": "{FORMAT}", "version": 1, "members": [[0,1],[1,2],[2,3],[3,0]],
              "is_rod": [false,false,false,false], "stiffness": [1,1,1,1],
              "rest_lengths": [1,1,1,1], "actuated": [true,true,true,true],
              "initial_guess": [[0,0,0],[1,0,0],[1,1,0],[0,1,0]]}}"#
        );
        let cases = [
            ("{not json", "f.json"),
            ("[1, 2]", "f.json"),
            (
                &good.replace("\"version\": 1", "\"version\": 3"),
                "f.json: version",
            ),
            (
                &good.replace("\"stiffness\"", "\"stifness\""),
                "f.json: stifness",
            ),
            (
                &good.replace("[4,5],[0,5]", "[4,5],[0,7]"),
                "f.json: members",
            ),
            (
                &good.replace("[4,5],[0,5]", "[4,5],[0]"),
                "f.json: members[9]",
            ),
            (
                &good.replace("100,100,100]", "100,100,\"x\"]"),
                "f.json: stiffness[11]",
            ),
            (
                &good.replace("100,100,100]", "100,100,-1]"),
                "f.json: stiffness",
            ),
            (&good.replace("3,3,3]", "3,3]"), "f.json: rest_lengths"),
            (
                &good.replace("[1,0,1]", "[1,0]"),
                "f.json: initial_guess[3]",
            ),
            (
                &good.replace(
                    "true,true,true,true,true,true,true,true,true,",
                    "false,false,false,false,false,false,false,false,false,",
                ),
                "f.json: actuated",
            ),
            (&mechanism, "f.json: rest_lengths"),
            (
                &three_prism_text(", \"rod_radius\": 0.01"),
                "f.json: rod_radius",
            ),
            (
                &three_prism_text(", \"rod_radius\": -0.01")
                    .replace("\"version\": 1", "\"version\": 2"),
                "f.json: rod_radius",
            ),
            (
                &three_prism_text(", \"actuator_limits\": [0.6, 1.0]")
                    .replace("\"version\": 1", "\"version\": 2"),
                "f.json: actuator_limits",
            ),
            (
                &three_prism_text(", \"actuator_limits\": [0.1]")
                    .replace("\"version\": 1", "\"version\": 2"),
                "f.json: actuator_limits",
            ),
            (
                &three_prism_text(", \"nominal_positions\": []"),
                "f.json: initial_guess",
            ),
        ];
        for (text, argument) in cases {
            let e = parse(text, "f.json").unwrap_err();
            assert_eq!(e.argument, argument, "{e}");
        }
    }
}
