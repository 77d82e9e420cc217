//! The immutable tensegrity model: nodes, members and nominal positions, validated data
//! only. Solving the nominal equilibrium is `equilibrium::nominal_equilibrium`'s job, and
//! verifying stored positions `Structure::with_nominal`'s (in `equilibrium`): this module
//! calls no solver, so reading the model never solves.

use crate::error::{check_finite, check_len, InputError, Result};
use sha2::{Digest, Sha256};
use std::collections::HashSet;

/// Whether a member pushes (rod) or pulls (cable) at the nominal state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MemberKind {
    Cable,
    Rod,
}

/// How a cable responds when it is shorter than its rest length.
///
/// `Linear` (the default, and every structure before this option): every member is a
/// bilateral spring, so such a cable pushes. `TensionOnly`: a cable carries
/// `mu max(0, l - rho)` and goes slack (no force, no stiffness) below its rest length, as a
/// real cable does; rods stay bilateral. See `docs/cables.md`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum CableLaw {
    #[default]
    Linear,
    TensionOnly,
}

crate::names::named_enum!(CableLaw, "cable_law", { Linear => "linear", TensionOnly => "tension_only" });

/// A linear elastic member between two nodes.
#[derive(Clone, Debug, PartialEq)]
pub struct Member {
    pub nodes: [usize; 2],
    pub kind: MemberKind,
    pub stiffness: f64,
    pub rest_length: f64,
    pub actuated: bool,
}

impl Member {
    /// A member from the flat arrays that files and Python use (`is_rod` as a flag).
    pub fn from_flags(
        nodes: [usize; 2],
        is_rod: bool,
        stiffness: f64,
        rest_length: f64,
        actuated: bool,
    ) -> Self {
        let kind = if is_rod {
            MemberKind::Rod
        } else {
            MemberKind::Cable
        };
        Self {
            nodes,
            kind,
            stiffness,
            rest_length,
            actuated,
        }
    }
}

/// Nominal positions of the same structure agree within this in every coordinate (length
/// units): far above the last-bit differences of solves on other CPUs, far below any
/// change of shape that matters (the dataset files' rule since schema version 1).
pub const SAME_NOMINAL_TOLERANCE: f64 = 1e-9;

/// Default rod radius as a fraction of the shortest rod's rest length: slender rods with a
/// diameter of 1/40 of their length, of the order of SUPERball's struts (about 1.7 m tubes
/// a few centimetres thick). An assumption of proportions, not a measured value; give the
/// robot's own with [`Structure::with_rules`].
pub const ROD_RADIUS_FRACTION: f64 = 1.0 / 80.0;

/// The default rod radius leaves at least this share of the nominal shape's closest rod
/// distance free (`2 r <= (1 - NOMINAL_ROD_CLEARANCE) d`): a robot is built with its rods
/// apart at its nominal shape.
pub const NOMINAL_ROD_CLEARANCE: f64 = 0.1;

/// Default actuator range as a fraction of the smallest actuated nominal rest length, below
/// the smallest and above the largest: the pool generator's default spread (six-bar 0.25 +/-
/// 0.1 gives (0.15, 0.35)).
pub const SPREAD_FRACTION: f64 = 0.4;

/// A validated tensegrity and its nominal positions (by construction through
/// `nominal_equilibrium` or `with_nominal`: the centred nominal equilibrium).
#[derive(Clone, Debug)]
pub struct Structure {
    num_nodes: usize,
    members: Vec<Member>,
    nominal_positions: Vec<f64>,
    cable_law: CableLaw,
    /// Radius of every rod (a bar, not a line): rods closer than twice this collide.
    rod_radius: f64,
    /// Range `(low, high)` of every actuated rest length that the actuators reach.
    actuator_limits: (f64, f64),
}

impl Structure {
    /// Validates the model and takes `nominal_positions` (3n values) as given: checked for
    /// shape, finiteness and no zero-length member, not for equilibrium. Build a model
    /// through `equilibrium::nominal_equilibrium` (solves from a guess) or
    /// `Structure::with_nominal` (verifies stored positions) unless the positions are known
    /// to be the centred nominal equilibrium.
    pub fn new(num_nodes: usize, members: Vec<Member>, nominal_positions: &[f64]) -> Result<Self> {
        Self::checked(num_nodes, members, nominal_positions, "nominal_positions")
    }

    /// [`Structure::new`] with the positions' argument named for the caller's message.
    pub(crate) fn checked(
        num_nodes: usize,
        members: Vec<Member>,
        positions: &[f64],
        positions_argument: &str,
    ) -> Result<Self> {
        // Two nodes leave nothing to solve once the six rigid-body motions are pinned.
        if num_nodes < 3 {
            return Err(InputError::new(
                "num_nodes",
                "needs at least 3 nodes (a structure in space; 2 nodes are one member)",
            ));
        }
        if members.is_empty() {
            return Err(InputError::new("members", "needs at least one member"));
        }
        let mut seen = HashSet::new();
        for (k, m) in members.iter().enumerate() {
            let [i, j] = m.nodes;
            if i >= num_nodes || j >= num_nodes {
                return Err(InputError::new(
                    "members",
                    format!("member {k} ({i}, {j}) names a node outside 0..{num_nodes}"),
                ));
            }
            if i == j {
                return Err(InputError::new(
                    "members",
                    format!("member {k} joins node {i} to itself"),
                ));
            }
            if !seen.insert((i.min(j), i.max(j))) {
                return Err(InputError::new(
                    "members",
                    format!("member {k} ({i}, {j}) duplicates an earlier member"),
                ));
            }
            if !(m.stiffness.is_finite() && m.stiffness > 0.0) {
                return Err(InputError::new(
                    "stiffness",
                    format!(
                        "member {k} has stiffness {} (must be finite and > 0)",
                        m.stiffness
                    ),
                ));
            }
            if !(m.rest_length.is_finite() && m.rest_length >= 0.0) {
                return Err(InputError::new(
                    "rest_lengths",
                    format!(
                        "member {k} has rest length {} (must be finite and >= 0)",
                        m.rest_length
                    ),
                ));
            }
        }
        let mut structure = Structure {
            num_nodes,
            members,
            nominal_positions: Vec::new(),
            cable_law: CableLaw::Linear,
            rod_radius: 0.0,
            actuator_limits: (0.0, f64::INFINITY),
        };
        let dof = structure.dof();
        if positions.len() != dof {
            return Err(InputError::new(
                positions_argument,
                format!(
                    "has {} values, expected {dof} ({num_nodes} nodes x 3)",
                    positions.len()
                ),
            ));
        }
        structure.check_positions(positions_argument, positions)?;
        structure.nominal_positions = positions.to_vec();
        structure.rod_radius = structure.default_rod_radius();
        structure.actuator_limits = structure.default_actuator_limits();
        Ok(structure)
    }

    /// [`ROD_RADIUS_FRACTION`] of the shortest rod rest length, reduced where needed so
    /// that the nominal rods keep [`NOMINAL_ROD_CLEARANCE`]; 0 without rods.
    pub fn default_rod_radius(&self) -> f64 {
        let shortest = self
            .members
            .iter()
            .filter(|m| m.kind == MemberKind::Rod)
            .map(|m| m.rest_length)
            .fold(f64::INFINITY, f64::min);
        if !shortest.is_finite() {
            return 0.0;
        }
        let nominal = crate::validity::min_rod_distance(self, &self.nominal_positions);
        (ROD_RADIUS_FRACTION * shortest).min(0.5 * (1.0 - NOMINAL_ROD_CLEARANCE) * nominal)
    }

    /// The smallest actuated nominal rest length minus [`SPREAD_FRACTION`] of it, to the
    /// largest plus the same; `(0, inf)` without actuated members.
    pub fn default_actuator_limits(&self) -> (f64, f64) {
        let actuated = self.members.iter().filter(|m| m.actuated);
        let (lo, hi) = actuated.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), m| {
            (l.min(m.rest_length), h.max(m.rest_length))
        });
        if lo > hi {
            return (0.0, f64::INFINITY);
        }
        let spread = SPREAD_FRACTION * lo;
        (lo - spread, hi + spread)
    }

    /// The same structure with its validity rules: `rod_radius` (>= 0, 0 = no clearance
    /// rule; the nominal rods must keep it) and `actuator_limits` (`0 <= low < high`,
    /// holding every actuated nominal rest length). None keeps the current value.
    pub fn with_rules(
        &self,
        rod_radius: Option<f64>,
        actuator_limits: Option<(f64, f64)>,
    ) -> Result<Self> {
        let mut out = self.clone();
        if let Some(r) = rod_radius {
            if !(r.is_finite() && r >= 0.0) {
                return Err(InputError::new(
                    "rod_radius",
                    format!("must be finite and >= 0, got {r}"),
                ));
            }
            let nominal = crate::validity::min_rod_distance(self, &self.nominal_positions);
            if 2.0 * r > nominal {
                return Err(InputError::new(
                    "rod_radius",
                    format!(
                        "{r} is too large: two rods of the nominal shape are {nominal:.6} apart, \
                         less than two radii"
                    ),
                ));
            }
            out.rod_radius = r;
        }
        if let Some(limits) = actuator_limits {
            crate::validity::check_limits(self, "actuator_limits", limits)?;
            out.actuator_limits = limits;
        }
        Ok(out)
    }

    /// Radius of every rod (see [`Structure::with_rules`]).
    pub fn rod_radius(&self) -> f64 {
        self.rod_radius
    }

    /// Range of every actuated rest length (see [`Structure::with_rules`]).
    pub fn actuator_limits(&self) -> (f64, f64) {
        self.actuator_limits
    }

    /// Whether the rules are the defaults (then files and digests leave them out, so data
    /// written before the rules existed still describes the same structure).
    pub fn default_rules(&self) -> bool {
        self.rod_radius == self.default_rod_radius()
            && self.actuator_limits == self.default_actuator_limits()
    }

    /// Pairs of rods `(j, k)`, `j < k` in member order, that share no node: the pairs
    /// whose clearance is checked (rods joined at a node touch by design).
    pub fn rod_pairs(&self) -> Vec<(usize, usize)> {
        let rods: Vec<usize> = (0..self.members.len())
            .filter(|&k| self.members[k].kind == MemberKind::Rod)
            .collect();
        let mut pairs = Vec::new();
        for (a, &j) in rods.iter().enumerate() {
            for &k in &rods[a + 1..] {
                let ([p, q], [u, v]) = (self.members[j].nodes, self.members[k].nodes);
                if p != u && p != v && q != u && q != v {
                    pairs.push((j, k));
                }
            }
        }
        pairs
    }

    pub fn num_nodes(&self) -> usize {
        self.num_nodes
    }

    pub fn num_members(&self) -> usize {
        self.members.len()
    }

    /// Degrees of freedom: three per node.
    pub fn dof(&self) -> usize {
        3 * self.num_nodes
    }

    pub fn members(&self) -> &[Member] {
        &self.members
    }

    /// The nominal rest lengths in member order.
    pub fn rest_lengths(&self) -> Vec<f64> {
        self.members.iter().map(|m| m.rest_length).collect()
    }

    /// Indices of the actuated members, in member order.
    pub fn actuated_indices(&self) -> Vec<usize> {
        (0..self.members.len())
            .filter(|&k| self.members[k].actuated)
            .collect()
    }

    /// The nominal positions as 3n values (the centred nominal equilibrium, unless built
    /// by [`Structure::new`] from positions that are not).
    pub fn nominal_positions(&self) -> &[f64] {
        &self.nominal_positions
    }

    /// The force law of the cables (`Linear` unless set by `Structure::with_cable_law`,
    /// which verifies the nominal equilibrium under the new law).
    pub fn cable_law(&self) -> CableLaw {
        self.cable_law
    }

    /// The same model under `law`, nominal positions unchanged and unchecked (the
    /// solver-aware `Structure::with_cable_law` verifies them).
    pub(crate) fn set_cable_law(&self, law: CableLaw) -> Self {
        Self {
            cable_law: law,
            ..self.clone()
        }
    }

    /// Same members and nominal shape, another actuated set. Default actuator limits become
    /// the new set's default; limits set explicitly are kept (and refused, naming
    /// `actuator_limits`, when they exclude a nominal rest length of the new set).
    pub fn with_actuated(&self, actuated: &[bool]) -> Result<Self> {
        if actuated.len() != self.members.len() {
            return Err(InputError::new(
                "actuated",
                format!(
                    "has {} flags for {} members",
                    actuated.len(),
                    self.members.len()
                ),
            ));
        }
        let explicit = self.actuator_limits != self.default_actuator_limits();
        let mut out = self.clone();
        for (m, &a) in out.members.iter_mut().zip(actuated) {
            m.actuated = a;
        }
        out.actuator_limits = out.default_actuator_limits();
        if explicit {
            // Limits the user chose are kept, and must still hold the new set's nominal.
            return out.with_rules(None, Some(self.actuator_limits));
        }
        Ok(out)
    }

    /// The first part in which `other` is not the same structure (`"num_nodes"`,
    /// `"members"`, `"is_rod"`, `"stiffness"`, `"rest_lengths"`, `"actuated"`,
    /// `"cable_law"`, `"nominal_positions"`, `"rod_radius"` or `"actuator_limits"`),
    /// or `None` when it is.
    ///
    /// Same structure means the same model data exactly (what the user chose: topology,
    /// kinds, stiffness, rest lengths, actuated set; `-0.0 == 0.0`) and nominal positions
    /// within [`SAME_NOMINAL_TOLERANCE`] in every coordinate: the nominal equilibrium is
    /// computed, and solves on other CPUs or builds may differ in the last bits.
    pub fn difference(&self, other: &Structure) -> Option<&'static str> {
        let (ours, theirs) = (&self.members, &other.members);
        let same = |f: &dyn Fn(&Member, &Member) -> bool| {
            ours.len() == theirs.len() && ours.iter().zip(theirs).all(|(a, b)| f(a, b))
        };
        if self.num_nodes != other.num_nodes {
            Some("num_nodes")
        } else if !same(&|a, b| a.nodes == b.nodes) {
            Some("members")
        } else if !same(&|a, b| a.kind == b.kind) {
            Some("is_rod")
        } else if !same(&|a, b| a.stiffness == b.stiffness) {
            Some("stiffness")
        } else if !same(&|a, b| a.rest_length == b.rest_length) {
            Some("rest_lengths")
        } else if !same(&|a, b| a.actuated == b.actuated) {
            Some("actuated")
        } else if self.cable_law != other.cable_law {
            Some("cable_law")
        } else if self
            .nominal_positions
            .iter()
            .zip(&other.nominal_positions)
            .any(|(a, b)| (a - b).abs() > SAME_NOMINAL_TOLERANCE)
        {
            Some("nominal_positions")
        } else if self.default_rules() && other.default_rules() {
            // Default rules follow from the rest of the model (the rod radius from nominal
            // positions, which compare within a tolerance): equal models, equal rules.
            None
        } else if self.rod_radius != other.rod_radius {
            Some("rod_radius")
        } else if self.actuator_limits != other.actuator_limits {
            Some("actuator_limits")
        } else {
            None
        }
    }

    /// `sha256:<64 hex>` over the canonical bytes of the exact model data (node count,
    /// then per member: node pair, rod flag, stiffness, rest length, actuated flag; all
    /// little-endian, `-0.0` written as `0.0`; then, only for a law other than linear, its
    /// name, so linear structures keep the digests they had before the option). Structures that are the same (see
    /// [`Structure::difference`]) share it; nominal positions are left out because they
    /// compare within a tolerance, which no hash can respect. Rules other than the defaults
    /// (rod radius, actuator limits) follow the members; default rules add nothing, so a
    /// digest stored before the rules existed still matches.
    pub fn digest(&self) -> String {
        let mut h = Sha256::new();
        h.update((self.num_nodes as u64).to_le_bytes());
        h.update((self.members.len() as u64).to_le_bytes());
        for m in &self.members {
            h.update((m.nodes[0] as u64).to_le_bytes());
            h.update((m.nodes[1] as u64).to_le_bytes());
            h.update([u8::from(m.kind == MemberKind::Rod), u8::from(m.actuated)]);
            // Adding 0.0 turns -0.0 into 0.0, which `difference` calls equal.
            h.update((m.stiffness + 0.0).to_le_bytes());
            h.update((m.rest_length + 0.0).to_le_bytes());
        }
        if self.cable_law != CableLaw::Linear {
            h.update(b"cable_law:");
            h.update(self.cable_law.as_str().as_bytes());
        }
        if !self.default_rules() {
            h.update(b"rules");
            for v in [
                self.rod_radius,
                self.actuator_limits.0,
                self.actuator_limits.1,
            ] {
                h.update((v + 0.0).to_le_bytes());
            }
        }
        let hex: String = h.finalize().iter().map(|b| format!("{b:02x}")).collect();
        format!("sha256:{hex}")
    }

    /// Rejects a rest-length vector of the wrong length, with non-finite or negative entries.
    pub fn check_rest_lengths(&self, argument: &str, rest: &[f64]) -> Result<()> {
        let m = self.members.len();
        check_len(argument, rest, m, &format!("{m} members per sample"))?;
        check_finite(argument, rest)?;
        if let Some(k) = rest.iter().position(|&r| r < 0.0) {
            return Err(InputError::new(
                argument,
                format!("entry {k} (member {}) is negative: {}", k % m, rest[k]),
            ));
        }
        Ok(())
    }

    /// Rejects positions of the wrong length, non-finite, or with a zero-length member.
    pub fn check_positions(&self, argument: &str, positions: &[f64]) -> Result<()> {
        let dof = self.dof();
        check_len(
            argument,
            positions,
            dof,
            &format!("{} nodes x 3 per sample", self.num_nodes),
        )?;
        check_finite(argument, positions)?;
        for (b, sample) in positions.chunks_exact(dof).enumerate() {
            for (k, m) in self.members.iter().enumerate() {
                let [i, j] = m.nodes;
                let d2: f64 = (0..3)
                    .map(|a| (sample[3 * i + a] - sample[3 * j + a]).powi(2))
                    .sum();
                if d2 <= f64::MIN_POSITIVE {
                    return Err(InputError::new(
                        argument,
                        format!("sample {b}: member {k} ({i}, {j}) has zero length"),
                    ));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::presets::{prism, six_bar};

    #[test]
    fn another_actuated_set_keeps_explicit_limits_and_moves_default_ones() {
        let six = six_bar();
        let all = vec![true; 24]
            .into_iter()
            .chain([false; 6])
            .collect::<Vec<_>>();
        let ruled = six
            .with_rules(None, Some((0.2, 0.3)))
            .expect("limits hold nominal");
        let same = ruled.with_actuated(&all).expect("same set");
        assert_eq!(same.actuator_limits(), (0.2, 0.3));
        assert_eq!(ruled.difference(&same), None);
        let half: Vec<bool> = (0..30).map(|k| k < 12).collect();
        let moved = six.with_actuated(&half).expect("default limits");
        assert_eq!(moved.actuator_limits(), moved.default_actuator_limits());
        // Rods actuated at nominal 0.5: the explicit limits exclude them.
        let rods: Vec<bool> = (0..30).map(|k| k >= 24).collect();
        let err = ruled
            .with_actuated(&rods)
            .expect_err("0.5 is outside (0.2, 0.3)");
        assert_eq!(err.argument, "actuator_limits");
    }

    /// `s` with member `k`'s stiffness replaced by `f(stiffness)`.
    fn with_stiffness(s: &Structure, k: usize, f: impl Fn(f64) -> f64) -> Structure {
        let mut members = s.members().to_vec();
        members[k].stiffness = f(members[k].stiffness);
        Structure::new(s.num_nodes(), members, s.nominal_positions()).expect("valid model")
    }

    #[test]
    fn new_takes_the_positions_as_given() {
        // Not an equilibrium: the six-bar's nominal shape scaled by two.
        let s = six_bar();
        let doubled: Vec<f64> = s.nominal_positions().iter().map(|v| 2.0 * v).collect();
        let model = Structure::new(12, s.members().to_vec(), &doubled).expect("data only");
        assert_eq!(model.nominal_positions(), &doubled[..]);
        let e = Structure::new(12, s.members().to_vec(), &doubled[..33]).unwrap_err();
        assert_eq!(e.argument, "nominal_positions");
        let twice = [doubled.clone(), doubled].concat();
        let e = Structure::new(12, s.members().to_vec(), &twice).unwrap_err();
        assert!(e.problem.contains("expected 36"), "{e}");
    }

    #[test]
    fn a_structure_is_the_same_as_its_file_round_trip() {
        let ruled = six_bar()
            .with_rules(Some(0.01), Some((0.2, f64::INFINITY)))
            .expect("valid rules");
        for s in [six_bar(), prism(7).expect("valid prism"), ruled] {
            let json = crate::dataset::structure_json(&s).to_string();
            // Default rules are left out of the metadata: files keep their bytes.
            assert_eq!(json.contains("rod_radius"), !s.default_rules());
            let value = serde_json::from_str(&json).expect("valid JSON");
            let back = crate::dataset::structure_from_json(&value).expect("reads back");
            assert_eq!(s.difference(&back), None);
            assert_eq!(s.digest(), back.digest());
            assert_eq!(s.nominal_positions(), back.nominal_positions()); // bit for bit
        }
    }

    #[test]
    fn rules_are_checked_and_named() {
        let s = six_bar();
        assert_eq!(
            (s.rod_radius(), s.actuator_limits()),
            (0.5 / 80.0, (0.15, 0.35))
        );
        let bad = |r: Option<f64>, l: Option<(f64, f64)>| s.with_rules(r, l).unwrap_err().argument;
        assert_eq!(bad(Some(-1e-3), None), "rod_radius");
        assert_eq!(bad(Some(f64::NAN), None), "rod_radius");
        assert_eq!(bad(Some(0.07), None), "rod_radius"); // nominal rods 0.122 apart
        assert_eq!(bad(None, Some((0.26, 0.4))), "actuator_limits");
        assert_eq!(bad(None, Some((0.1, 0.24))), "actuator_limits");
        assert_eq!(bad(None, Some((-0.1, 0.4))), "actuator_limits");
        // A large prism's rods are closer than 1/40 of their length: the default gives way.
        let p = prism(200).expect("valid prism");
        let d = crate::validity::min_rod_distance(&p, p.nominal_positions());
        let rod = p.members().iter().filter(|m| m.kind == MemberKind::Rod);
        let shortest = rod.map(|m| m.rest_length).fold(f64::INFINITY, f64::min);
        assert!(p.rod_radius() < ROD_RADIUS_FRACTION * shortest);
        assert!((2.0 * p.rod_radius() - 0.9 * d).abs() < 1e-12);
        // That default follows the nominal positions, which compare within a tolerance: the
        // same prism solved a hair apart has another default radius, and is the same.
        let mut x = p.nominal_positions().to_vec();
        for (k, v) in x.iter_mut().enumerate() {
            *v += 1e-13 * ((k as f64) * 0.77).sin();
        }
        crate::geometry::center(&mut x);
        let q = Structure::with_nominal(p.num_nodes(), p.members().to_vec(), &x).expect("same");
        assert!(q.default_rules() && q.rod_radius() != p.rod_radius());
        assert_eq!(p.difference(&q), None);
        assert_eq!(p.digest(), q.digest());
        let ruled = q.with_rules(Some(0.001), None).expect("a smaller radius");
        assert_eq!(p.difference(&ruled), Some("rod_radius"));
    }

    #[test]
    fn one_ulp_of_stiffness_is_another_structure() {
        let s = six_bar();
        let next = with_stiffness(&s, 3, |mu| f64::from_bits(mu.to_bits() + 1));
        assert_eq!(s.difference(&next), Some("stiffness"));
        assert_ne!(s.digest(), next.digest());
        let flags: Vec<bool> = (0..30).map(|k| k < 12).collect();
        let fewer = s.with_actuated(&flags).expect("30 flags");
        assert_eq!(s.difference(&fewer), Some("actuated"));
        assert_ne!(s.digest(), fewer.digest());
        assert_eq!(
            s.difference(&prism(3).expect("valid prism")),
            Some("num_nodes")
        );
    }

    #[test]
    fn nominal_positions_compare_within_the_stated_tolerance() {
        let s = six_bar();
        let moved = |by: f64| {
            let mut x = s.nominal_positions().to_vec();
            x[7] += by;
            Structure::new(12, s.members().to_vec(), &x).expect("valid model")
        };
        let near = moved(0.5 * SAME_NOMINAL_TOLERANCE);
        assert_eq!(s.difference(&near), None);
        assert_eq!(s.digest(), near.digest());
        assert_eq!(
            s.difference(&moved(2.0 * SAME_NOMINAL_TOLERANCE)),
            Some("nominal_positions")
        );
    }

    #[test]
    fn negative_zero_rest_length_is_zero() {
        let s = six_bar();
        let rest_zero = |zero: f64| {
            let mut members = s.members().to_vec();
            members[0].rest_length = zero;
            Structure::new(12, members, s.nominal_positions()).expect("valid model")
        };
        let (plus, minus) = (rest_zero(0.0), rest_zero(-0.0));
        assert_eq!(plus.difference(&minus), None);
        assert_eq!(plus.digest(), minus.digest());
        let d = plus.digest();
        assert!(d.starts_with("sha256:") && d.len() == 7 + 64, "{d}");
    }
}
