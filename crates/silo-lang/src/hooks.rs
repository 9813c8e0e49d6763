//! E0601 and E0602: a hook's rhai code against the host API ([`silo_plan::hook_api`]), at check
//! time. rhai resolves names only when a line runs, so without this a misspelt variable or
//! function fails the run when the hook first fires — after the fill and the settle.
//!
//! What is refused: code that does not compile (E0601); a variable that is neither a hook
//! variable nor defined by the code, a function that is neither the host's, rhai's standard
//! library's nor the code's own, a host function given the wrong number of arguments, any
//! module (`import`, `math::…`), and a string or array literal over the sandbox's limits
//! (E0602). Every problem carries its line and column within the hook's code.

use silo_plan::hook_api;
use std::collections::{BTreeMap, BTreeSet};

/// One problem in a hook's code: E0601 (`syntax`) or E0602, at `line`, `col` (1-based).
pub struct Problem {
    /// The code does not compile (E0601), rather than naming what is not there (E0602).
    pub syntax: bool,
    /// The code runs, but likely not as meant (W0603): integer division, `log` of a number.
    pub warning: bool,
    /// What is wrong.
    pub message: String,
    /// How to fix it, when there is something to say.
    pub help: Option<String>,
    /// Line within the hook's code (1-based).
    pub line: usize,
    /// Column within that line (1-based).
    pub col: usize,
}

fn engine() -> rhai::Engine {
    let mut e = rhai::Engine::new();
    e.set_module_resolver(rhai::module_resolvers::DummyModuleResolver::new());
    e.set_max_expr_depths(hook_api::MAX_EXPR_DEPTHS.0, hook_api::MAX_EXPR_DEPTHS.1);
    // The code as written: the optimiser would fold `if time > 1.0 { … }` with the scope's
    // placeholder values into nothing, and what is inside would never be checked.
    e.set_optimization_level(rhai::OptimizationLevel::None);
    e
}

/// What a hook expression is known to be, where the code says so without running it.
#[derive(Clone, Copy, PartialEq, Debug)]
enum Ty {
    Num,
    Str,
}

impl Ty {
    fn name(self) -> &'static str {
        match self {
            Ty::Num => "a number",
            Ty::Str => "a string",
        }
    }
}

/// The type of a hook variable (as silo-script sets it: `stage` a string, the rest numbers).
fn variable_ty(name: &str) -> Option<Ty> {
    match name {
        "stage" => Some(Ty::Str),
        _ if hook_api::VARIABLES.iter().any(|v| v.0 == name) => Some(Ty::Num),
        _ => None,
    }
}

/// The names a hook's code declares: all of them, and the types of those whose value keeps the
/// type it was declared with (one `let`, never assigned).
struct Names {
    declared: BTreeSet<String>,
    lets: BTreeMap<String, Option<Ty>>,
}

/// The type of `e` where it is certain: literals, hook variables the code does not redefine,
/// `let`s of a known type that are never assigned, and arithmetic on those.
fn ty_of(e: &rhai::Expr, own: &Names) -> Option<Ty> {
    use rhai::Expr;
    match e {
        Expr::IntegerConstant(..) | Expr::FloatConstant(..) => Some(Ty::Num),
        Expr::StringConstant(..) | Expr::InterpolatedString(..) => Some(Ty::Str),
        Expr::Variable(v, ..) => match own.lets.get(v.1.as_str()) {
            Some(t) => *t,
            None if own.declared.contains(v.1.as_str()) => None,
            None => variable_ty(v.1.as_str()),
        },
        Expr::FnCall(x, _) if x.op_token.is_some() && x.args.len() == 2 => {
            let (a, b) = (ty_of(&x.args[0], own)?, ty_of(&x.args[1], own)?);
            match (x.name.as_str(), a, b) {
                ("+", Ty::Str, _) | ("+", _, Ty::Str) => Some(Ty::Str),
                ("+" | "-" | "*" | "/" | "%" | "**", Ty::Num, Ty::Num) => Some(Ty::Num),
                _ => None,
            }
        }
        Expr::FnCall(x, _) if x.op_token.is_some() && x.args.len() == 1 => {
            (x.name == "-" && ty_of(&x.args[0], own) == Some(Ty::Num)).then_some(Ty::Num)
        }
        _ => None,
    }
}

/// The argument types of the host functions (silo-script registers exactly these).
fn host_args(name: &str) -> &'static [Ty] {
    match name {
        "set_base_velocity" => &[Ty::Num],
        "mark" => &[Ty::Str],
        "record" => &[Ty::Str, Ty::Num],
        _ => &[],
    }
}

/// Names of the functions rhai's standard packages provide, and rhai's built-in calls.
fn std_functions() -> &'static BTreeSet<String> {
    static NAMES: std::sync::OnceLock<BTreeSet<String>> = std::sync::OnceLock::new();
    NAMES.get_or_init(|| {
        let mut names: BTreeSet<String> = engine()
            .gen_fn_signatures(true)
            .iter()
            .filter_map(|s| s.split('(').next())
            .map(|n| n.trim().rsplit(' ').next().unwrap_or("").to_string())
            .collect();
        for k in [
            "print",
            "debug",
            "type_of",
            "Fn",
            "call",
            "curry",
            "is_shared",
            "is_def_fn",
            "is_def_var",
            "eval",
        ] {
            names.insert(k.to_string());
        }
        names
    })
}

fn pos(p: rhai::Position) -> (usize, usize) {
    (p.line().unwrap_or(1), p.position().unwrap_or(1))
}

/// Every problem of `src` as hook code.
pub fn check(src: &str) -> Vec<Problem> {
    let mut e = engine();
    e.set_strict_variables(true);
    let mut scope = rhai::Scope::new();
    for (name, _) in hook_api::VARIABLES {
        match *name {
            "stage" => scope.push_constant(*name, String::new()),
            "step" | "grains" => scope.push_constant(*name, 0_i64),
            _ => scope.push_constant(*name, 0.0_f64),
        };
    }
    let ast = match e.compile_with_scope(&scope, src) {
        Ok(a) => a,
        Err(err) => {
            let (line, col) = pos(err.1);
            let p = match &*err.0 {
                rhai::ParseErrorType::VariableUndefined(v) => Problem {
                    syntax: false,
                    warning: false,
                    message: format!("hook: unknown variable `{v}`"),
                    help: Some(
                        crate::diag::did_you_mean(v, hook_api::VARIABLES.iter().map(|x| x.0))
                            .unwrap_or_else(|| {
                                format!(
                                    "a hook sees {}; define others with `let`",
                                    hook_api::VARIABLES
                                        .iter()
                                        .map(|x| x.0)
                                        .collect::<Vec<_>>()
                                        .join(", ")
                                )
                            }),
                    ),
                    line,
                    col,
                },
                rhai::ParseErrorType::ModuleUndefined(m) => Problem {
                    syntax: false,
                    warning: false,
                    message: format!("hook: `{m}::…` names a module; hooks have none"),
                    help: Some("rhai's standard functions are called without a module: `sin(x)`".into()),
                    line,
                    col,
                },
                other => Problem {
                    syntax: true,
                    warning: false,
                    message: format!("rhai: {other}"),
                    help: Some(
                        "the hook's code is rhai (https://rhai.rs); fix it or move it to a .rhai file"
                            .into(),
                    ),
                    line,
                    col,
                },
            };
            return vec![p];
        }
    };
    let own: BTreeSet<String> = ast.iter_functions().map(|f| f.name.to_string()).collect();
    // Names the code declares (`let`, `const`, `for`, function parameters): not the host's. A
    // name declared once by `let` and never assigned keeps the type of its first value.
    let mut declared: BTreeSet<String> = BTreeSet::new();
    let mut bound: BTreeSet<String> = BTreeSet::new();
    let mut times: BTreeMap<String, usize> = BTreeMap::new();
    for f in ast.iter_functions() {
        for p in f.params.iter() {
            bound.insert(p.to_string());
            declared.insert(p.to_string());
            *times.entry(p.to_string()).or_default() += 2;
        }
    }
    ast.walk(&mut |path: &[rhai::ASTNode]| {
        let mut add = |name: &str, n: usize| {
            declared.insert(name.to_string());
            *times.entry(name.to_string()).or_default() += n;
        };
        match path.last() {
            Some(rhai::ASTNode::Stmt(rhai::Stmt::Var(x, ..))) => {
                bound.insert(x.0.name.to_string());
                add(x.0.name.as_str(), 1)
            }
            Some(rhai::ASTNode::Stmt(rhai::Stmt::For(x, _))) => {
                bound.insert(x.0.name.to_string());
                add(x.0.name.as_str(), 2);
                if let Some(c) = &x.1 {
                    bound.insert(c.name.to_string());
                    add(c.name.as_str(), 2);
                }
            }
            Some(rhai::ASTNode::Stmt(rhai::Stmt::Assignment(x))) => {
                if let rhai::Expr::Variable(v, ..) = &x.1.lhs {
                    add(v.1.as_str(), 2);
                }
            }
            _ => {}
        }
        true
    });
    let mut names = Names {
        declared,
        lets: BTreeMap::new(),
    };
    ast.walk(&mut |path: &[rhai::ASTNode]| {
        if let Some(rhai::ASTNode::Stmt(rhai::Stmt::Var(x, ..))) = path.last()
            && times.get(x.0.name.as_str()) == Some(&1)
        {
            let t = ty_of(&x.1, &names);
            names.lets.insert(x.0.name.to_string(), t);
        }
        true
    });
    let declared = names;
    let mut out = Vec::new();
    // A rhai function sees only its parameters and its own `let`s, not the hook's variables:
    // `fn f() { time * 2.0 }` stops the run with "Variable not found" when it is called.
    let fns = ast.clone_functions_only();
    let mut in_fns: BTreeSet<String> = ast
        .iter_functions()
        .flat_map(|f| f.params.iter().map(|p| p.to_string()).collect::<Vec<_>>())
        .collect();
    fns.walk(&mut |path: &[rhai::ASTNode]| {
        if let Some(rhai::ASTNode::Stmt(rhai::Stmt::Var(x, ..))) = path.last() {
            in_fns.insert(x.0.name.to_string());
        }
        true
    });
    fns.walk(&mut |path: &[rhai::ASTNode]| {
        if let Some(rhai::ASTNode::Expr(rhai::Expr::Variable(v, _, p))) = path.last()
            && variable_ty(v.1.as_str()).is_some()
            && !in_fns.contains(v.1.as_str())
        {
            let (line, col) = pos(*p);
            out.push(Problem {
                syntax: false,
                warning: false,
                message: format!("hook: `{}` is not visible inside a function (`fn`)", v.1),
                help: Some(format!(
                    "rhai functions see only their parameters: pass it in, e.g. `fn f({0}) {{ … }}` called as `f({0})`",
                    v.1
                )),
                line,
                col,
            });
        }
        true
    });
    let host = |n: &str| hook_api::FUNCTIONS.iter().find(|f| f.0 == n);
    let mut warnings = Vec::new();
    let mut report = |p: rhai::Position, message: String, help: Option<String>| {
        let (line, col) = pos(p);
        out.push(Problem {
            syntax: false,
            warning: false,
            message,
            help,
            line,
            col,
        });
    };
    let known = |n: &str| host(n).is_some() || own.contains(n) || std_functions().contains(n);
    ast.walk(&mut |path: &[rhai::ASTNode]| {
        let Some(node) = path.last() else {
            return true;
        };
        match node {
            // rhai's `log` of a number is the base-10 logarithm, not a line in the run log.
            rhai::ASTNode::Expr(rhai::Expr::FnCall(x, p)) | rhai::ASTNode::Stmt(rhai::Stmt::FnCall(x, p))
                if x.op_token.is_none()
                    && x.name == "log"
                    && x.args.len() == 1
                    && !own.contains("log")
                    && (ty_of(&x.args[0], &declared) == Some(Ty::Num) || is_int(&x.args[0], &bound)) =>
            {
                warnings.push((
                    *p,
                    "hook: `log` of a number is rhai's base-10 logarithm (`log(100.0)` is 2), not a line in the run log".into(),
                    Some("to write the value to the run log: `log(`x = ${x}`)` or `log(\"x = \" + x)`; for the natural logarithm: `ln(x)`".into()),
                ));
            }
            // The hook variables are the engine's state, read-only: assigning one stops the run
            // ("cannot modify constant") when the line runs.
            rhai::ASTNode::Stmt(rhai::Stmt::Assignment(x)) => {
                if let rhai::Expr::Variable(v, _, p) = &x.1.lhs
                    && variable_ty(v.1.as_str()).is_some()
                    && !bound.contains(v.1.as_str())
                {
                    report(
                        *p,
                        format!(
                            "hook: `{}` is read-only (the engine's value, given to the hook): assigning it stops the run",
                            v.1
                        ),
                        Some(match v.1.as_str() {
                            "base_z" | "base_velocity" => "move the base with `set_base_velocity(v)`".into(),
                            _ => format!("keep your own value in a `let`: `let my_{0} = {0};`", v.1),
                        }),
                    );
                }
            }
            // A host function in method form: the object is its first argument.
            rhai::ASTNode::Expr(rhai::Expr::MethodCall(x, p))
                if host(x.name.as_str()).is_some() && !own.contains(x.name.as_str()) =>
            {
                let name = x.name.as_str();
                let (_, arities) = host(name).expect("guarded");
                let n = x.args.len() + 1;
                if !arities.contains(&n) {
                    report(
                        *p,
                        format!(
                            "hook: `obj.{name}(…)` is `{name}(obj, …)`, {n} argument{}; `{name}` takes {}",
                            if n == 1 { "" } else { "s" },
                            arities.iter().map(|a| a.to_string()).collect::<Vec<_>>().join(" or ")
                        ),
                        Some(format!("call it as a function: `{name}(…)`")),
                    );
                } else if let Some(rhai::ASTNode::Expr(rhai::Expr::Dot(d, ..))) =
                    path.len().checked_sub(2).map(|i| &path[i])
                    && let Some(want) = host_args(name).first()
                    && let Some(got) = ty_of(&d.lhs, &declared)
                    && got != *want
                {
                    report(
                        d.lhs.start_position(),
                        format!(
                            "hook: `obj.{name}(…)` passes `obj` as the first argument of `{name}`, which takes {}, given {}",
                            want.name(),
                            got.name()
                        ),
                        Some(format!("call it as a function: `{name}(…)`")),
                    );
                }
            }
            rhai::ASTNode::Stmt(rhai::Stmt::Import(_, p)) => report(
                *p,
                "hook: `import` is not available (hooks have no modules)".into(),
                Some("put the code in the hook, or in a .rhai file the hook names".into()),
            ),
            rhai::ASTNode::Expr(rhai::Expr::FnCall(x, p) | rhai::Expr::MethodCall(x, p))
            | rhai::ASTNode::Stmt(rhai::Stmt::FnCall(x, p))
                if x.op_token.is_none() =>
            {
                let name = x.name.as_str();
                let method = matches!(node, rhai::ASTNode::Expr(rhai::Expr::MethodCall(..)));
                if x.is_qualified() {
                    report(
                        *p,
                        format!("hook: `{}::{name}` names a module; hooks have none", x.namespace),
                        None,
                    );
                } else if !known(name) {
                    let names = hook_api::FUNCTIONS
                        .iter()
                        .map(|f| f.0)
                        .chain(own.iter().map(String::as_str));
                    report(
                        *p,
                        format!("hook: unknown function `{name}`"),
                        Some(crate::diag::did_you_mean(name, names).unwrap_or_else(|| {
                            format!(
                                "a hook may call {} and rhai's standard functions",
                                hook_api::FUNCTIONS
                                    .iter()
                                    .map(|f| format!("{}()", f.0))
                                    .collect::<Vec<_>>()
                                    .join(", ")
                            )
                        })),
                    );
                } else if let Some((_, arities)) = host(name)
                    && !method
                    && !own.contains(name)
                    && arities.contains(&x.args.len())
                {
                    for (k, (arg, want)) in x.args.iter().zip(host_args(name)).enumerate() {
                        if let Some(got) = ty_of(arg, &declared)
                            && got != *want
                        {
                            report(
                                arg.start_position(),
                                format!(
                                    "hook: `{name}` takes {} as its {}argument, given {}",
                                    want.name(),
                                    match (x.args.len(), k) {
                                        (1, _) => "",
                                        (_, 0) => "first ",
                                        _ => "second ",
                                    },
                                    got.name()
                                ),
                                Some(match want {
                                    Ty::Num => "give it a number [CGS], e.g. `-0.05` or a hook variable".into(),
                                    Ty::Str => "give it a name in quotes, e.g. `\"avalanche\"`".into(),
                                }),
                            );
                        }
                    }
                } else if let Some((_, arities)) = host(name)
                    && !method
                    && !own.contains(name)
                    && !arities.contains(&x.args.len())
                {
                    report(
                        *p,
                        format!(
                            "hook: `{name}` takes {} argument{}, given {}",
                            arities
                                .iter()
                                .map(|a| a.to_string())
                                .collect::<Vec<_>>()
                                .join(" or "),
                            if arities == &[1] { "" } else { "s" },
                            x.args.len()
                        ),
                        None,
                    );
                } else if host(name).is_none()
                    && !method
                    && !own.contains(name)
                    && !x.args.is_empty()
                    && x.args.iter().any(|a| is_int(a, &bound))
                    && lacks_int_overload(name, &x.args, &bound)
                {
                    report(
                        *p,
                        format!(
                            "hook: `{name}` has no integer version: given an integer, it stops the run (\"function not found: {name} (i64)\")"
                        ),
                        Some("give it a float: `sqrt(4.0 * 981.0)`, or `to_float(n)`".into()),
                    );
                }
            }
            // Integer division, silently rounded toward zero (`1 / 5` is 0).
            rhai::ASTNode::Expr(rhai::Expr::FnCall(x, p))
                if x.op_token.is_some()
                    && x.name == "/"
                    && x.args.len() == 2
                    && is_int(&x.args[0], &bound)
                    && is_int(&x.args[1], &bound)
                    && int_value(&x.args[0])
                        .zip(int_value(&x.args[1]))
                        .is_none_or(|(a, b)| b != 0 && a % b != 0) =>
            {
                let shown = match (int_value(&x.args[0]), int_value(&x.args[1])) {
                    (Some(a), Some(b)) => format!(" (`{a} / {b}` is {})", a / b),
                    _ => String::new(),
                };
                warnings.push((
                    *p,
                    format!("hook: `/` between integers rounds toward zero{shown}"),
                    Some("write a float to get a fraction: `1.0 / 5.0`, or `to_float(n) / 5.0`".into()),
                ));
            }
            // Arithmetic between a string and a number stops the run when the line first runs;
            // a comparison between them is never true (rhai compares values of one type only).
            rhai::ASTNode::Expr(rhai::Expr::FnCall(x, p))
                if x.op_token.is_some() && x.args.len() == 2 =>
            {
                let op = x.name.as_str();
                let (a, b) = (ty_of(&x.args[0], &declared), ty_of(&x.args[1], &declared));
                if let (Some(a), Some(b)) = (a, b)
                    && a != b
                {
                    if matches!(op, "-" | "*" | "/" | "%" | "**") {
                        report(
                            *p,
                            format!("hook: `{op}` between {} and {} (the run would stop here)", a.name(), b.name()),
                            Some("only `+` joins a string and a number (into a string)".into()),
                        );
                    } else if matches!(op, "==" | "!=" | "<" | ">" | "<=" | ">=") {
                        report(
                            *p,
                            format!(
                                "hook: `{op}` compares {} with {}: it is {} true",
                                a.name(),
                                b.name(),
                                if op == "!=" { "always" } else { "never" }
                            ),
                            Some("`stage` is the stage's name (a string, e.g. `stage == \"lower\"`); the other hook variables are numbers".into()),
                        );
                    }
                }
            }
            rhai::ASTNode::Expr(rhai::Expr::StringConstant(s, p)) if s.len() > hook_api::MAX_STRING => {
                report(
                    *p,
                    format!(
                        "hook: a string of {} bytes, over the sandbox's {} (the run would stop here)",
                        s.len(),
                        hook_api::MAX_STRING
                    ),
                    None,
                )
            }
            rhai::ASTNode::Expr(rhai::Expr::Array(v, p)) if v.len() > hook_api::MAX_COLLECTION => {
                report(
                    *p,
                    format!(
                        "hook: an array of {} elements, over the sandbox's {}",
                        v.len(),
                        hook_api::MAX_COLLECTION
                    ),
                    None,
                )
            }
            _ => {}
        }
        true
    });
    for (p, message, help) in warnings {
        let (line, col) = pos(p);
        out.push(Problem {
            syntax: false,
            warning: true,
            message,
            help,
            line,
            col,
        });
    }
    out
}

/// Whether `e` is certainly an integer: an integer literal, `step` or `grains` (unless the code
/// binds the name itself), or integer arithmetic of those.
fn is_int(e: &rhai::Expr, bound: &BTreeSet<String>) -> bool {
    use rhai::Expr;
    match e {
        Expr::IntegerConstant(..) => true,
        Expr::Variable(v, ..) => {
            matches!(v.1.as_str(), "step" | "grains") && !bound.contains(v.1.as_str())
        }
        Expr::FnCall(x, _) if x.op_token.is_some() => {
            matches!(x.name.as_str(), "+" | "-" | "*" | "/" | "%")
                && !x.args.is_empty()
                && x.args.iter().all(|a| is_int(a, bound))
        }
        _ => false,
    }
}

/// The value of an integer literal (or of `-literal`).
fn int_value(e: &rhai::Expr) -> Option<i64> {
    match e {
        rhai::Expr::IntegerConstant(v, _) => Some(*v),
        rhai::Expr::FnCall(x, _) if x.op_token.is_some() && x.name == "-" && x.args.len() == 1 => {
            int_value(&x.args[0]).map(|v| -v)
        }
        _ => None,
    }
}

/// Whether rhai's standard function `name` has signatures of this arity, none of which takes an
/// integer where `args` certainly are integers (`sqrt`, `exp`, `ln`, `sin`, … take floats only).
fn lacks_int_overload(name: &str, args: &[rhai::Expr], bound: &BTreeSet<String>) -> bool {
    static SIGS: std::sync::OnceLock<BTreeMap<String, Vec<Vec<String>>>> =
        std::sync::OnceLock::new();
    let sigs = SIGS.get_or_init(|| {
        let mut m: BTreeMap<String, Vec<Vec<String>>> = BTreeMap::new();
        for s in engine().gen_fn_signatures(true) {
            let Some((head, rest)) = s.split_once('(') else {
                continue;
            };
            let Some((params, _)) = rest.split_once(')') else {
                continue;
            };
            let n = head.trim().rsplit(' ').next().unwrap_or("").to_string();
            let types = params
                .split(',')
                .filter(|p| !p.trim().is_empty())
                .map(|p| p.rsplit(':').next().unwrap_or("").trim().to_string())
                .collect();
            m.entry(n).or_default().push(types);
        }
        m
    });
    let Some(all) = sigs.get(name) else {
        return false;
    };
    let same_arity: Vec<&Vec<String>> = all.iter().filter(|t| t.len() == args.len()).collect();
    let takes_int = |t: &str| {
        t.contains("i64")
            || t.contains("INT")
            || t.contains("Dynamic")
            || t == "?"
            || t == "_"
            || t.is_empty()
    };
    !same_arity.is_empty()
        && !same_arity.iter().any(|t| {
            t.iter()
                .zip(args)
                .all(|(ty, a)| !is_int(a, bound) || takes_int(ty))
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn messages(src: &str) -> Vec<String> {
        check(src).into_iter().map(|p| p.message).collect()
    }

    #[test]
    fn the_host_api_passes() {
        let ok = "let v = -0.5 * (grains / 40.0);\nif time > 0.1 && base_normal > 2.0 * base_normal_mean { mark(\"a\"); end_stage(); }\n\
                  set_base_velocity(v); record(\"ke\", kinetic_energy); log(`t = ${time}`);\n\
                  fn twice(x) { x * 2.0 } let y = twice(base_z).abs(); print(y.to_string());\n\
                  let a = [1, 2, 3]; a.push(4); let s = sqrt(left_normal + right_normal);";
        assert!(messages(ok).is_empty(), "{:?}", messages(ok));
        for f in [
            "../../../stdlib/lower_in_steps.rhai",
            "../../../stdlib/stop_at_avalanche.rhai",
        ] {
            let src = std::fs::read_to_string(
                concat!(env!("CARGO_MANIFEST_DIR"), "/src/").to_string() + f,
            )
            .unwrap();
            assert!(messages(&src).is_empty(), "{f}: {:?}", messages(&src));
        }
    }

    #[test]
    fn unknown_names_and_modules_are_found_where_they_are() {
        let p = check("let a = 1;\nif tme > 1.0 { end_stage(); }");
        assert_eq!(p.len(), 1);
        assert!(
            p[0].message.contains("unknown variable `tme`"),
            "{}",
            p[0].message
        );
        assert_eq!(p[0].help.as_deref(), Some("did you mean `time`?"));
        assert_eq!((p[0].line, p[0].col), (2, 4));
        let m = messages("set_base_velocty(1.0);\nend_stage(1);\nimport \"x\" as y;");
        assert!(
            m[0].contains("unknown function `set_base_velocty`"),
            "{m:?}"
        );
        assert!(
            m.iter()
                .any(|x| x.contains("`end_stage` takes 0 arguments, given 1")),
            "{m:?}"
        );
        assert!(
            m.iter().any(|x| x.contains("`import` is not available")),
            "{m:?}"
        );
        let m = messages("let z = math::sin(1.0);");
        assert!(m[0].contains("`math::…` names a module"), "{m:?}");
        let long = format!("log(\"{}\");", "x".repeat(hook_api::MAX_STRING + 1));
        assert!(
            messages(&long)[0].contains("over the sandbox's"),
            "{:?}",
            messages(&long)
        );
        assert!(check("let x = ;")[0].syntax);
    }

    /// What is inside an `if` on a hook variable is checked too (the optimiser would fold the
    /// condition with the checker's placeholder values and drop the block unread).
    #[test]
    fn code_under_a_condition_is_checked() {
        for src in [
            "if time > 1.0 { set_base_velocty(1.0); }",
            "if stage == \"lower\" { set_base_velocty(1.0); }",
            "if grains > 10 && step < 5 { set_base_velocty(1.0); } else { end_stage(); }",
            "while false { set_base_velocty(1.0); }",
        ] {
            let m = messages(src);
            assert!(
                m.len() == 1 && m[0].contains("unknown function `set_base_velocty`"),
                "{src}: {m:?}"
            );
        }
    }

    /// Types the code states without running: a host function given a string for a number (or
    /// the reverse), arithmetic between a string and a number, and a comparison of a string with
    /// a number (never true) are refused where they are; `+` joining them, a name the code
    /// redefines, and what cannot be known are not.
    #[test]
    fn stated_types_are_checked() {
        let one = |src: &str, want: &str, at: (usize, usize)| {
            let p = check(src);
            assert!(
                p.len() == 1 && p[0].message.contains(want) && !p[0].syntax,
                "{src}: {:?}",
                p.iter().map(|p| &p.message).collect::<Vec<_>>()
            );
            assert_eq!((p[0].line, p[0].col), at, "{src}");
        };
        one(
            "set_base_velocity(\"fast\");",
            "`set_base_velocity` takes a number as its argument, given a string",
            (1, 19),
        );
        one(
            "let n = 3;\nmark(step);",
            "`mark` takes a string as its argument, given a number",
            (2, 6),
        );
        one(
            "record(1, 2.0);",
            "`record` takes a string as its first argument",
            (1, 8),
        );
        one(
            "record(\"h\", `${time}`);",
            "`record` takes a number as its second argument",
            (1, 13),
        );
        one(
            "let a = time - \"x\";",
            "`-` between a number and a string",
            (1, 14),
        );
        one(
            "let a = 2 * (\"v\" + time);",
            "`*` between a number and a string",
            (1, 11),
        );
        one(
            "let a = 1.0;\nlet b = a * \"x\";",
            "`*` between a number and a string",
            (2, 11),
        );
        one(
            "let n = \"aval\"; let m = n + 1; set_base_velocity(m);",
            "given a string",
            (1, 50),
        );
        one(
            "if stage == 1.0 { end_stage(); }",
            "`==` compares a string with a number: it is never true",
            (1, 10),
        );
        one(
            "if base_z != \"x\" { end_stage(); }",
            "it is always true",
            (1, 11),
        );
        one(
            "fn f() { time * 2.0 }\nset_base_velocity(-f());",
            "`time` is not visible inside a function",
            (1, 10),
        );
        for ok in [
            "let a = \"t = \" + time; log(a); mark(stage + \"!\");",
            "let v = -(time * 2); set_base_velocity(v); record(\"v\", -v / 2.0 ** 2);",
            "let stage = 2.0; if stage == 1.0 { end_stage(); }",
            "fn f(time) { time * 2 } let x = f(\"a\"); if stage != \"lower\" { mark(stage); }",
            "let x = [1, \"a\"]; set_base_velocity(x[0]);",
            "let v = \"a\"; v = 1.0; set_base_velocity(v);",
            "let v = \"a\"; v += 1; mark(v);",
            "let v = 1.0; if time > 1.0 { let v = \"x\"; mark(v); } set_base_velocity(v);",
            "for time in [\"a\"] { mark(time); }",
            "fn f(time) { let base_z = 1.0; time * base_z } set_base_velocity(f(time));",
        ] {
            assert!(messages(ok).is_empty(), "{ok}: {:?}", messages(ok));
        }
    }
}

#[cfg(test)]
mod round_two {
    use super::*;

    fn found(src: &str) -> Vec<(String, bool, (usize, usize))> {
        check(src)
            .into_iter()
            .map(|p| (p.message, p.warning, (p.line, p.col)))
            .collect()
    }

    /// The hook variables are read-only, in every assignment form; a name the code binds is its own.
    #[test]
    fn read_only_quantities_cannot_be_assigned() {
        for (src, at) in [
            ("time = 1.0;", (1, 1)),
            ("let a = 1;\nbase_z += 0.5;", (2, 1)),
            ("kinetic_energy *= 2.0;", (1, 1)),
            ("if time > 1.0 { step = 3; }", (1, 17)),
        ] {
            let f = found(src);
            assert!(
                f.len() == 1 && f[0].0.contains("is read-only") && !f[0].1,
                "{src}: {f:?}"
            );
            assert_eq!(f[0].2, at, "{src}");
        }
        for ok in [
            "let time = 1.0; time = 2.0;",
            "fn f(base_z) { base_z = 1.0; base_z } let x = f(1.0);",
        ] {
            assert!(found(ok).is_empty(), "{ok}: {:?}", found(ok));
        }
    }

    /// A host function in method form has the object as its first argument.
    #[test]
    fn host_functions_in_method_form() {
        for (src, want) in [
            ("let x = 1.0; x.end_stage();", "`end_stage` takes 0"),
            (
                "let v = -0.1; v.set_base_velocity(2.0);",
                "`set_base_velocity` takes 1",
            ),
            (
                "let n = 3.0; n.mark();",
                "which takes a string, given a number",
            ),
            (
                "\"a\".set_base_velocity();",
                "which takes a number, given a string",
            ),
        ] {
            let f = found(src);
            assert!(f.len() == 1 && f[0].0.contains(want), "{src}: {f:?}");
        }
        for ok in [
            "\"avalanche\".mark();",
            "let v = -0.1; v.set_base_velocity();",
        ] {
            assert!(found(ok).is_empty(), "{ok}: {:?}", found(ok));
        }
    }

    /// rhai's float-only functions given an integer stop the run: found here, at the call.
    #[test]
    fn float_only_functions_given_integers() {
        for src in [
            "let v = sqrt(4 * 981);",
            "let e = exp(2);",
            "let s = sin(-1);",
            "let r = sqrt(grains);",
        ] {
            let f = found(src);
            assert!(
                f.len() == 1 && f[0].0.contains("has no integer version") && !f[0].1,
                "{src}: {f:?}"
            );
        }
        for ok in [
            "let v = sqrt(4.0 * 981.0);",
            "let a = abs(-3);",
            "let m = max(1, 2);",
            "let v = sqrt(time);",
            "let s = sqrt(to_float(grains));",
        ] {
            assert!(found(ok).is_empty(), "{ok}: {:?}", found(ok));
        }
    }

    /// Integer division and `log` of a number run, but rarely as meant: warnings.
    #[test]
    fn surprising_builtins_warn() {
        let f = found("let t = 1 / 5;");
        assert!(
            f.len() == 1 && f[0].1 && f[0].0.contains("`1 / 5` is 0"),
            "{f:?}"
        );
        let f = found("let k = step / 1000;");
        assert!(f.len() == 1 && f[0].1, "{f:?}");
        let f = found("log(kinetic_energy);");
        assert!(
            f.len() == 1 && f[0].1 && f[0].0.contains("base-10"),
            "{f:?}"
        );
        for ok in [
            "let t = 10 / 5;",
            "let t = 1.0 / 5.0;",
            "let t = time / 5;",
            "log(\"ke = \" + kinetic_energy);",
            "log(`t = ${time}`);",
        ] {
            assert!(found(ok).is_empty(), "{ok}: {:?}", found(ok));
        }
    }
}

/// What a hook's code does, where the code says so: for the checks that need the plan (which
/// stage the hook runs in, at which point, whether the stage has the probe it reads).
#[derive(Debug, Default)]
pub struct Effects {
    /// Where it calls `end_stage()` (line, column), if it does.
    pub ends_stage: Option<(usize, usize)>,
    /// Where it calls `set_base_velocity(…)`, if it does.
    pub sets_velocity: Option<(usize, usize)>,
    /// Where it reads `base_normal_mean` (the running mean of the stage's `wall_forces` samples).
    pub reads_base_mean: Option<(usize, usize)>,
    /// String literals compared with `stage` (`stage == "lowr"`), with their positions.
    pub stage_names: Vec<(String, (usize, usize))>,
}

/// The [`Effects`] of `src` (empty when it does not compile: E0601 says so).
pub fn effects(src: &str) -> Effects {
    let mut out = Effects::default();
    let mut scope = rhai::Scope::new();
    for (name, _) in hook_api::VARIABLES {
        scope.push_constant(*name, 0.0_f64);
    }
    let Ok(ast) = engine().compile_with_scope(&scope, src) else {
        return out;
    };
    let mut bound: BTreeSet<String> = BTreeSet::new();
    ast.walk(&mut |path: &[rhai::ASTNode]| {
        if let Some(rhai::ASTNode::Stmt(rhai::Stmt::Var(x, ..))) = path.last() {
            bound.insert(x.0.name.to_string());
        }
        true
    });
    let own: BTreeSet<String> = ast.iter_functions().map(|f| f.name.to_string()).collect();
    let is_stage = |e: &rhai::Expr| matches!(e, rhai::Expr::Variable(v, ..) if v.1 == "stage" && !bound.contains("stage"));
    ast.walk(&mut |path: &[rhai::ASTNode]| {
        match path.last() {
            Some(
                rhai::ASTNode::Expr(rhai::Expr::FnCall(x, p))
                | rhai::ASTNode::Stmt(rhai::Stmt::FnCall(x, p)),
            ) if x.op_token.is_none() && !own.contains(x.name.as_str()) => match x.name.as_str() {
                "end_stage" => {
                    out.ends_stage.get_or_insert(pos(*p));
                }
                "set_base_velocity" => {
                    out.sets_velocity.get_or_insert(pos(*p));
                }
                _ => {}
            },
            Some(rhai::ASTNode::Expr(rhai::Expr::FnCall(x, _)))
                if x.op_token.is_some()
                    && matches!(x.name.as_str(), "==" | "!=")
                    && x.args.len() == 2 =>
            {
                for (a, b) in [(&x.args[0], &x.args[1]), (&x.args[1], &x.args[0])] {
                    if is_stage(a)
                        && let rhai::Expr::StringConstant(s, p) = b
                    {
                        out.stage_names.push((s.to_string(), pos(*p)));
                    }
                }
            }
            Some(rhai::ASTNode::Expr(rhai::Expr::Variable(v, _, p)))
                if v.1 == "base_normal_mean" && !bound.contains("base_normal_mean") =>
            {
                out.reads_base_mean.get_or_insert(pos(*p));
            }
            _ => {}
        }
        true
    });
    out
}
