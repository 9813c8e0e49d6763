//! The settable keys, the names an expression may use, stage kinds, probes and hook points.

use super::*;

/// A settable key: canonical name, dimension, whether it must be given.
pub(super) struct KeySpec {
    pub(super) key: &'static str,
    pub(super) dim: Dim,
    pub(super) required: bool,
}

pub(super) const KEYS: &[KeySpec] = &[
    KeySpec {
        key: "silo.width",
        dim: Dim::LENGTH,
        required: true,
    },
    KeySpec {
        key: "silo.wall_friction",
        dim: Dim::ONE,
        required: false,
    },
    KeySpec {
        key: "silo.base_height",
        dim: Dim::LENGTH,
        required: false,
    },
    KeySpec {
        key: "grains.count",
        dim: Dim::ONE,
        required: true,
    },
    KeySpec {
        key: "grains.radius",
        dim: Dim::LENGTH,
        required: true,
    },
    KeySpec {
        key: "grains.density",
        dim: Dim::AREAL_DENSITY,
        required: true,
    },
    KeySpec {
        key: "grains.friction",
        dim: Dim::ONE,
        required: true,
    },
    KeySpec {
        key: "contact.t_coll",
        dim: Dim::TIME,
        required: true,
    },
    KeySpec {
        key: "contact.restitution",
        dim: Dim::ONE,
        required: true,
    },
    KeySpec {
        key: "contact.k_n",
        dim: Dim::STIFFNESS,
        required: false,
    },
    KeySpec {
        key: "contact.k_s",
        dim: Dim::STIFFNESS,
        required: false,
    },
    KeySpec {
        key: "contact.gamma_n",
        dim: Dim::DAMPING,
        required: false,
    },
    KeySpec {
        key: "contact.gamma_s",
        dim: Dim::DAMPING,
        required: false,
    },
    // A rule name (`stop`, `clamp`, `freeze`), not a number: read by `lower::cap_rule`,
    // refused in expressions and sweeps.
    KeySpec {
        key: "contact.cap",
        dim: Dim::ONE,
        required: false,
    },
    KeySpec {
        key: "integrator.dt",
        dim: Dim::TIME,
        required: false,
    },
    KeySpec {
        key: "neighbor.skin_factor",
        dim: Dim::ONE,
        required: false,
    },
    KeySpec {
        key: "gravity",
        dim: Dim::ACCELERATION,
        required: false,
    },
    KeySpec {
        key: "seed",
        dim: Dim::ONE,
        required: false,
    },
];

/// Keys whose value is a name from a fixed list, not a quantity.
pub(super) const CHOICE_KEYS: &[&str] = &["contact.cap"];

/// Sweepable parts of `grains.radius`.
pub(super) const RADIUS_PARTS: &[&str] = &["grains.radius.mean", "grains.radius.half_width"];

pub(super) fn spec(key: &str) -> Option<&'static KeySpec> {
    KEYS.iter().find(|k| k.key == key)
}

/// Canonical key of a top-level assignment (`dt` → `integrator.dt`).
pub(super) fn canonical(key: &str) -> String {
    match key {
        "dt" => "integrator.dt".into(),
        "t_coll" => "contact.t_coll".into(),
        k => k.to_string(),
    }
}

/// Longest chain of definitions (`let a = b`, `let b = c`, …) evaluated before giving up: the
/// evaluation recurses along it.
pub(super) const MAX_DEFINITION_DEPTH: usize = 200;

/// Names an expression may use besides keys and `let`s.
pub(super) const NAMES: &[&str] = &[
    "pi",
    "g",
    "t_coll",
    "dt",
    "max_diameter",
    "mean_diameter",
    "m_ave",
    "radius.mean",
    "radius.half_width",
    "grains.radius.mean",
    "grains.radius.half_width",
];

/// Stage kinds and their keys.
pub(super) fn stage_keys(kind: &str) -> &'static [&'static str] {
    match kind {
        "fill" => &["lattice", "spacing", "speed"],
        "settle" => &["max_time"],
        "lower" => &["base_velocity", "duration", "distance"],
        "custom" => &["duration", "base_velocity"],
        _ => &[],
    }
}

/// The settings a probe of `kind` takes (besides `every` and `on`).
pub(super) fn probe_args(kind: &str) -> &'static [&'static str] {
    match kind {
        "wall_profile" => &["bin"],
        "stress_field" => &["cells_across", "assignment"],
        _ => &[],
    }
}

pub(super) const STAGE_KINDS: &[&str] = &["fill", "settle", "lower", "custom"];
pub(super) const PROBES: &[&str] = &[
    "wall_forces",
    "wall_profile",
    "stress_field",
    "wall_force_distribution",
    "psi6",
    "snapshot",
];
pub(super) const HOOK_POINTS: &[&str] = &["on_stage_start", "on_stage_end", "on_sample"];
