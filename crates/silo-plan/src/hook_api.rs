//! The host API a hook's rhai code sees: its variables, its functions and the sandbox's limits.
//! One list, read by the checker (`silo check` refuses a hook that names anything else) and by
//! `silo-script`, which registers exactly these (its tests check both ways).

/// Read-only variables in a hook's scope, with their units (CGS).
pub const VARIABLES: &[(&str, &str)] = &[
    ("time", "s"),
    ("step", ""),
    ("stage", "the stage's name"),
    ("grains", ""),
    ("base_normal", "dyn"),
    ("base_tangential", "dyn"),
    (
        "base_normal_mean",
        "dyn, mean over the stage's samples so far",
    ),
    ("left_normal", "dyn"),
    ("left_tangential", "dyn"),
    ("right_normal", "dyn"),
    ("right_tangential", "dyn"),
    ("kinetic_energy", "erg"),
    ("base_z", "cm"),
    ("column_height", "cm"),
];

/// Functions a hook may call, with the argument counts each accepts.
pub const FUNCTIONS: &[(&str, &[usize])] = &[
    ("set_base_velocity", &[1]),
    ("end_stage", &[0]),
    ("mark", &[1]),
    ("record", &[2]),
    ("log", &[1]),
];

/// Most rhai operations one call of a hook may take.
pub const MAX_OPERATIONS: u64 = 1_000_000;
/// Deepest call nesting.
pub const MAX_CALL_LEVELS: usize = 32;
/// Longest string, in bytes.
pub const MAX_STRING: usize = 10_000;
/// Largest array or map.
pub const MAX_COLLECTION: usize = 10_000;
/// Deepest expression nesting (top level, inside functions).
pub const MAX_EXPR_DEPTHS: (usize, usize) = (64, 32);
