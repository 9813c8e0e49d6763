//! Quantities with dimensions, in the internal CGS system, and evaluation of expressions.

use std::fmt;

/// Dimension exponents of length, mass and time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Dim {
    /// Length exponent.
    pub l: i32,
    /// Mass exponent.
    pub m: i32,
    /// Time exponent.
    pub t: i32,
}

impl Dim {
    /// Dimensionless.
    pub const ONE: Dim = Dim { l: 0, m: 0, t: 0 };
    /// Length [cm].
    pub const LENGTH: Dim = Dim { l: 1, m: 0, t: 0 };
    /// Time [s].
    pub const TIME: Dim = Dim { l: 0, m: 0, t: 1 };
    /// Mass [g].
    pub const MASS: Dim = Dim { l: 0, m: 1, t: 0 };
    /// Velocity [cm/s].
    pub const VELOCITY: Dim = Dim { l: 1, m: 0, t: -1 };
    /// Acceleration [cm/s²].
    pub const ACCELERATION: Dim = Dim { l: 1, m: 0, t: -2 };
    /// Areal density [g/cm²].
    pub const AREAL_DENSITY: Dim = Dim { l: -2, m: 1, t: 0 };
    /// Energy [erg].
    pub const ENERGY: Dim = Dim { l: 2, m: 1, t: -2 };
    /// Force [dyn].
    pub const FORCE: Dim = Dim { l: 1, m: 1, t: -2 };
    /// Stiffness [g/s²].
    pub const STIFFNESS: Dim = Dim { l: 0, m: 1, t: -2 };
    /// Damping [g/s].
    pub const DAMPING: Dim = Dim { l: 0, m: 1, t: -1 };

    fn mul(self, o: Dim) -> Dim {
        Dim {
            l: self.l + o.l,
            m: self.m + o.m,
            t: self.t + o.t,
        }
    }
    fn pow(self, k: i32) -> Dim {
        Dim {
            l: self.l * k,
            m: self.m * k,
            t: self.t * k,
        }
    }
}

impl fmt::Display for Dim {
    /// Written as CGS units: `cm`, `g/cm^2`, `1` for dimensionless.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let named = [
            (Dim::ONE, "a plain number"),
            (Dim::LENGTH, "a length (cm)"),
            (Dim::TIME, "a time (s)"),
            (Dim::MASS, "a mass (g)"),
            (Dim::VELOCITY, "a velocity (cm/s)"),
            (Dim::ACCELERATION, "an acceleration (cm/s^2)"),
            (Dim::AREAL_DENSITY, "an areal density (g/cm^2)"),
            (Dim::ENERGY, "an energy (erg)"),
            (Dim::FORCE, "a force (dyn)"),
            (Dim::STIFFNESS, "a stiffness (g/s^2)"),
            (Dim::DAMPING, "a damping coefficient (g/s)"),
        ];
        if let Some((_, n)) = named.iter().find(|(d, _)| d == self) {
            return write!(f, "{n}");
        }
        let mut parts = Vec::new();
        for (e, u) in [(self.m, "g"), (self.l, "cm"), (self.t, "s")] {
            match e {
                0 => {}
                1 => parts.push(u.to_string()),
                e => parts.push(format!("{u}^{e}")),
            }
        }
        write!(f, "a quantity in {}", parts.join("·"))
    }
}

impl Dim {
    /// The CGS unit of this dimension as the tables write it: `cm`, `s`, `cm/s^2`, `g/cm^2`,
    /// `erg`, `dyn`; "" for a plain number.
    pub fn cgs_unit(&self) -> String {
        let named = [(Dim::ONE, ""), (Dim::ENERGY, "erg"), (Dim::FORCE, "dyn")];
        if let Some((_, n)) = named.iter().find(|(d, _)| d == self) {
            return n.to_string();
        }
        let (mut num, mut den) = (Vec::new(), Vec::new());
        for (e, u) in [(self.m, "g"), (self.l, "cm"), (self.t, "s")] {
            let part = |e: i32| {
                if e == 1 {
                    u.to_string()
                } else {
                    format!("{u}^{e}")
                }
            };
            match e.cmp(&0) {
                std::cmp::Ordering::Greater => num.push(part(e)),
                std::cmp::Ordering::Less => den.push(part(-e)),
                std::cmp::Ordering::Equal => {}
            }
        }
        let num = if num.is_empty() {
            "1".to_string()
        } else {
            num.join(" ")
        };
        if den.is_empty() {
            num
        } else {
            format!("{num}/{}", den.join(" "))
        }
    }
}

/// A value in CGS with its dimension.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quantity {
    /// Value in CGS units.
    pub value: f64,
    /// Dimension.
    pub dim: Dim,
}

impl Quantity {
    /// A dimensionless number.
    pub fn number(v: f64) -> Quantity {
        Quantity {
            value: v,
            dim: Dim::ONE,
        }
    }
    /// A value of dimension `dim` (already in CGS).
    pub fn new(value: f64, dim: Dim) -> Quantity {
        Quantity { value, dim }
    }
}

/// Factor to CGS and dimension of a unit name.
pub fn unit(name: &str) -> Option<(f64, Dim)> {
    Some(match name {
        "cm" => (1.0, Dim::LENGTH),
        "mm" => (0.1, Dim::LENGTH),
        "m" => (100.0, Dim::LENGTH),
        "g" => (1.0, Dim::MASS),
        "kg" => (1000.0, Dim::MASS),
        "s" => (1.0, Dim::TIME),
        "ms" => (1e-3, Dim::TIME),
        "us" | "µs" | "μs" => (1e-6, Dim::TIME),
        "dyn" => (1.0, Dim::FORCE),
        "N" => (1e5, Dim::FORCE),
        "erg" => (1.0, Dim::ENERGY),
        "J" => (1e7, Dim::ENERGY),
        "rad" => (1.0, Dim::ONE),
        _ => return None,
    })
}

/// Converts `value unit…` to a CGS quantity.
pub fn quantity(value: f64, unit_factors: &[(String, i32)]) -> Option<Quantity> {
    let mut q = Quantity::number(value);
    for (name, e) in unit_factors {
        let (f, d) = unit(name)?;
        q.value *= f.powi(*e);
        q.dim = q.dim.mul(d.pow(*e));
    }
    Some(q)
}

/// Arithmetic on quantities; errors are messages for `dimension-mismatch` / `invalid-arithmetic`.
pub enum EvalError {
    /// Incompatible dimensions (message).
    Dimension(String),
    /// No finite value (message).
    Arithmetic(String),
}

/// Applies a binary operator.
pub fn binary(op: char, a: Quantity, b: Quantity) -> Result<Quantity, EvalError> {
    let r = match op {
        '+' | '-' => {
            if a.dim != b.dim {
                return Err(EvalError::Dimension(format!(
                    "cannot {} {} and {}",
                    if op == '+' { "add" } else { "subtract" },
                    a.dim,
                    b.dim
                )));
            }
            Quantity::new(
                if op == '+' {
                    a.value + b.value
                } else {
                    a.value - b.value
                },
                a.dim,
            )
        }
        '*' => Quantity::new(a.value * b.value, a.dim.mul(b.dim)),
        '/' => {
            if b.value == 0.0 {
                return Err(EvalError::Arithmetic("division by zero".into()));
            }
            Quantity::new(a.value / b.value, a.dim.mul(b.dim.pow(-1)))
        }
        '^' => {
            if b.dim != Dim::ONE {
                return Err(EvalError::Dimension(format!(
                    "an exponent must be a plain number, not {}",
                    b.dim
                )));
            }
            if a.dim != Dim::ONE {
                let k = b.value;
                if k.fract() != 0.0 || k.abs() > 12.0 {
                    return Err(EvalError::Arithmetic(format!(
                        "{} can only be raised to a small whole power, not {k}",
                        a.dim
                    )));
                }
                Quantity::new(a.value.powi(k as i32), a.dim.pow(k as i32))
            } else {
                Quantity::number(a.value.powf(b.value))
            }
        }
        _ => return Err(EvalError::Arithmetic(format!("unknown operator {op}"))),
    };
    if r.value.is_finite() {
        Ok(r)
    } else {
        Err(EvalError::Arithmetic(
            "the result is not a finite number".into(),
        ))
    }
}

/// Applies a built-in function.
pub fn call(name: &str, args: &[Quantity]) -> Result<Quantity, EvalError> {
    let one = |args: &[Quantity]| -> Result<Quantity, EvalError> {
        match args {
            [a] => Ok(*a),
            _ => Err(EvalError::Arithmetic(format!(
                "{name}() takes one argument, not {}",
                args.len()
            ))),
        }
    };
    match name {
        "sqrt" => {
            let a = one(args)?;
            if a.dim.l % 2 != 0 || a.dim.m % 2 != 0 || a.dim.t % 2 != 0 {
                return Err(EvalError::Dimension(format!(
                    "sqrt of {} has no unit",
                    a.dim
                )));
            }
            if a.value < 0.0 {
                return Err(EvalError::Arithmetic("sqrt of a negative value".into()));
            }
            Ok(Quantity::new(
                a.value.sqrt(),
                Dim {
                    l: a.dim.l / 2,
                    m: a.dim.m / 2,
                    t: a.dim.t / 2,
                },
            ))
        }
        "abs" => one(args).map(|a| Quantity::new(a.value.abs(), a.dim)),
        // Rounding, for counts computed from expressions (`round(4000 * (0.5 cm / r)^2)`):
        // half away from zero, as f64::round.
        "round" => one(args).map(|a| Quantity::new(a.value.round(), a.dim)),
        "floor" => one(args).map(|a| Quantity::new(a.value.floor(), a.dim)),
        "ceil" => one(args).map(|a| Quantity::new(a.value.ceil(), a.dim)),
        "min" | "max" => {
            let first = args.first().ok_or_else(|| {
                EvalError::Arithmetic(format!("{name}() needs at least one argument"))
            })?;
            let mut r = *first;
            for a in &args[1..] {
                if a.dim != first.dim {
                    return Err(EvalError::Dimension(format!(
                        "{name}() of {} and {}",
                        first.dim, a.dim
                    )));
                }
                r.value = if name == "min" {
                    r.value.min(a.value)
                } else {
                    r.value.max(a.value)
                };
            }
            Ok(r)
        }
        _ => Err(EvalError::Arithmetic(format!(
            "unknown function `{name}` (known: sqrt, abs, min, max, round, floor, ceil)"
        ))),
    }
}
