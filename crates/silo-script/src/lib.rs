//! `silo-script`: rhai hooks for silo runs, sandboxed. [`RhaiHooks`] compiles each hook of a
//! plan once and runs it at its point with a read-only view of the run; the script acts through
//! `set_base_velocity(v)`, `end_stage()`, `mark(name)`, `record(name, value)` and `log(text)`.
//!
//! The sandbox: no module imports (the resolver is replaced), no file, network or process
//! access (rhai has none built in), and limits on operations, call depth, string, array and map
//! sizes. A script that loops forever or allocates without bound is stopped with an error that
//! names the hook's `.silo` line; the run stops and keeps everything measured so far.

use rhai::{AST, Dynamic, Engine, Scope};
use silo_dem::run::{HookActions, HookView, Hooks};
use silo_dem::{DemError, Result};
use silo_plan::Plan;
use std::sync::{Arc, Mutex};

/// Limits of the sandbox (one list with the checker's: [`silo_plan::hook_api`]).
pub use silo_plan::hook_api::{MAX_CALL_LEVELS, MAX_COLLECTION, MAX_OPERATIONS, MAX_STRING};

/// The compiled hooks of one plan.
pub struct RhaiHooks {
    engine: Engine,
    asts: Vec<(AST, String)>,
    actions: Arc<Mutex<HookActions>>,
}

/// A hook that failed to compile or run.
#[derive(Debug, thiserror::Error)]
pub enum ScriptError {
    /// The hook's rhai code does not parse.
    #[error("hook at {origin} does not compile: {source}")]
    Compile {
        /// The hook's `file:line`.
        origin: String,
        /// What rhai said.
        #[source]
        source: rhai::ParseError,
    },
    /// The hook raised an error or broke a sandbox limit while it ran.
    #[error("hook at {origin}: {source}")]
    Run {
        /// The hook's `file:line`.
        origin: String,
        /// What rhai said.
        #[source]
        source: Box<rhai::EvalAltResult>,
    },
}

/// `file:N` (the hook's first line) and a position within the hook's code → `file:line:col`
/// of that position in the file (`origin` unchanged where either is unknown).
fn at(origin: &str, p: rhai::Position) -> String {
    let (Some(line), Some((file, first))) = (p.line(), origin.rsplit_once(':')) else {
        return origin.to_string();
    };
    let Ok(first) = first.parse::<usize>() else {
        return origin.to_string();
    };
    match p.position() {
        Some(col) => format!("{file}:{}:{col}", first + line - 1),
        None => format!("{file}:{}", first + line - 1),
    }
}

impl From<ScriptError> for DemError {
    fn from(e: ScriptError) -> DemError {
        DemError::Hook(silo_dem::Cause::new(e))
    }
}

impl RhaiHooks {
    /// Compiles every hook of `plan`.
    pub fn new(plan: &Plan) -> Result<RhaiHooks> {
        let mut engine = Engine::new();
        engine.set_module_resolver(rhai::module_resolvers::DummyModuleResolver::new());
        engine.set_max_operations(MAX_OPERATIONS);
        engine.set_max_call_levels(MAX_CALL_LEVELS);
        engine.set_max_string_size(MAX_STRING);
        engine.set_max_array_size(MAX_COLLECTION);
        engine.set_max_map_size(MAX_COLLECTION);
        engine.set_max_expr_depths(
            silo_plan::hook_api::MAX_EXPR_DEPTHS.0,
            silo_plan::hook_api::MAX_EXPR_DEPTHS.1,
        );
        let actions = Arc::new(Mutex::new(HookActions::default()));
        let a = actions.clone();
        engine.register_fn("set_base_velocity", move |v: f64| {
            a.lock()
                .map(|mut x| x.base_velocity = Some(v))
                .unwrap_or(())
        });
        let a = actions.clone();
        engine.register_fn("set_base_velocity", move |v: i64| {
            a.lock()
                .map(|mut x| x.base_velocity = Some(v as f64))
                .unwrap_or(())
        });
        let a = actions.clone();
        engine.register_fn("end_stage", move || {
            a.lock().map(|mut x| x.end_stage = true).unwrap_or(())
        });
        let a = actions.clone();
        engine.register_fn("mark", move |name: &str| {
            a.lock()
                .map(|mut x| x.records.push((name.to_string(), 1.0)))
                .unwrap_or(())
        });
        let a = actions.clone();
        engine.register_fn("record", move |name: &str, v: f64| {
            a.lock()
                .map(|mut x| x.records.push((name.to_string(), v)))
                .unwrap_or(())
        });
        let a = actions.clone();
        engine.register_fn("record", move |name: &str, v: i64| {
            a.lock()
                .map(|mut x| x.records.push((name.to_string(), v as f64)))
                .unwrap_or(())
        });
        let a = actions.clone();
        engine.register_fn("log", move |s: &str| {
            a.lock()
                .map(|mut x| x.logs.push(s.to_string()))
                .unwrap_or(())
        });
        let a = actions.clone();
        engine.on_print(move |s| {
            if let Ok(mut x) = a.lock() {
                x.logs.push(s.to_string());
            }
        });
        let mut asts = Vec::new();
        for h in &plan.hooks {
            let ast = engine
                .compile(&h.source)
                .map_err(|source| ScriptError::Compile {
                    origin: h.origin.clone(),
                    source,
                })?;
            asts.push((ast, h.origin.clone()));
        }
        Ok(RhaiHooks {
            engine,
            asts,
            actions,
        })
    }
}

impl Hooks for RhaiHooks {
    fn call(&mut self, hook: usize, v: &HookView) -> Result<HookActions> {
        let (ast, origin) = &self.asts[hook];
        if let Ok(mut a) = self.actions.lock() {
            *a = HookActions::default();
        }
        let mut scope = Scope::new();
        let w = &v.obs.walls;
        scope.push_constant("time", v.time);
        scope.push_constant("step", v.step as i64);
        scope.push_constant("stage", v.stage.to_string());
        scope.push_constant("grains", v.grains as i64);
        scope.push_constant("base_normal", w.base_normal);
        scope.push_constant("base_tangential", w.base_tangential);
        scope.push_constant("base_normal_mean", v.base_normal_mean);
        scope.push_constant("left_normal", w.left_normal);
        scope.push_constant("left_tangential", w.left_tangential);
        scope.push_constant("right_normal", w.right_normal);
        scope.push_constant("right_tangential", w.right_tangential);
        scope.push_constant("kinetic_energy", v.obs.kinetic_energy);
        scope.push_constant("base_z", v.obs.base_z);
        scope.push_constant("column_height", v.obs.column_height);
        self.engine
            .run_ast_with_scope(&mut scope, ast)
            .map_err(|mut source| {
                // "hook at f.silo:12:19: …" where the failing line is, not the hook's first
                // line with rhai's "(line 3, position 19)" within the code.
                let origin = at(origin, source.position());
                source.clear_position();
                ScriptError::Run { origin, source }
            })?;
        let _ = Dynamic::UNIT;
        Ok(self.actions.lock().map(|a| a.clone()).unwrap_or_default())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use silo_dem::measure::{Observation, WallForces};
    use silo_plan::hook_api;
    use silo_plan::{Hook, HookPoint};

    fn hooks(source: &str) -> RhaiHooks {
        let mut plan = Plan::paper(10, 1);
        plan.hooks = vec![Hook {
            point: HookPoint::Sample,
            stage: None,
            every: 1,
            source: source.into(),
            origin: "test:1".into(),
        }];
        RhaiHooks::new(&plan).unwrap()
    }

    fn view_call(h: &mut RhaiHooks) -> Result<HookActions> {
        let obs = Observation {
            step: 7,
            time: 0.5,
            base_z: -1.0,
            walls: WallForces::default(),
            kinetic_energy: 2.0,
            column_height: 20.0,
            stress: None,
            wall_profile: None,
            wall_contacts: None,
            psi6: None,
            contacts: None,
        };
        let v = HookView {
            stage: "lower",
            step: 7,
            time: 0.5,
            obs: &obs,
            base_normal_mean: 3.0,
            grains: 10,
        };
        h.call(0, &v)
    }

    /// The functions registered are exactly `hook_api::FUNCTIONS`, with their arities: the
    /// checker's list and the runtime cannot drift apart.
    #[test]
    fn registers_exactly_the_host_functions() {
        let h = hooks("");
        let mut got: Vec<(String, usize)> = h
            .engine
            .gen_fn_signatures(false)
            .iter()
            .map(|s| {
                let name = s.split('(').next().unwrap_or("").to_string();
                let args = s
                    .split('(')
                    .nth(1)
                    .and_then(|r| r.split(')').next())
                    .map_or(0, |a| a.split(',').filter(|x| !x.trim().is_empty()).count());
                (name, args)
            })
            .collect();
        got.sort();
        got.dedup();
        let mut want: Vec<(String, usize)> = hook_api::FUNCTIONS
            .iter()
            .flat_map(|(n, ar)| ar.iter().map(|a| (n.to_string(), *a)))
            .collect();
        want.sort();
        assert_eq!(got, want);
    }

    /// Every variable of `hook_api::VARIABLES` is in a hook's scope, with its value.
    #[test]
    fn every_host_variable_is_in_scope() {
        let names: Vec<&str> = hook_api::VARIABLES.iter().map(|v| v.0).collect();
        let src = format!(
            "let all = [{}]; record(\"n\", all.len());",
            names.join(", ")
        );
        let mut h = hooks(&src);
        let a = view_call(&mut h).unwrap();
        assert_eq!(a.records, vec![("n".to_string(), names.len() as f64)]);
        let mut h =
            hooks("record(\"t\", time); record(\"m\", base_normal_mean); record(\"s\", step);");
        let a = view_call(&mut h).unwrap();
        assert_eq!(
            a.records,
            vec![("t".into(), 0.5), ("m".into(), 3.0), ("s".into(), 7.0)]
        );
        // A name outside the API fails at run time, as `silo check` (E0602) says it will.
        let mut h = hooks("record(\"x\", tme);");
        assert!(view_call(&mut h).is_err());
    }

    fn script_error(e: &DemError) -> &ScriptError {
        match e {
            DemError::Hook(c) => c
                .get()
                .downcast_ref::<ScriptError>()
                .expect("a ScriptError"),
            other => panic!("expected a hook error, got {other:?}"),
        }
    }

    /// Hook failures arrive as `DemError::Hook` holding a typed [`ScriptError`] that names the
    /// hook's line; the sandbox's limits are errors of the run, not hangs.
    #[test]
    fn hook_errors_are_typed_and_name_the_hook() {
        let mut plan = Plan::paper(10, 1);
        plan.hooks = vec![Hook {
            point: HookPoint::Sample,
            stage: None,
            every: 1,
            source: "let x = ;".into(),
            origin: "exp.silo:12".into(),
        }];
        let e = RhaiHooks::new(&plan).err().expect("does not compile");
        assert!(
            matches!(script_error(&e), ScriptError::Compile { origin, .. } if origin == "exp.silo:12")
        );
        assert!(
            e.to_string()
                .starts_with("hook at exp.silo:12 does not compile"),
            "{e}"
        );

        let mut h = hooks("throw \"too deep\";");
        let e = view_call(&mut h).unwrap_err();
        assert!(matches!(script_error(&e), ScriptError::Run { .. }));
        assert!(
            e.to_string().contains("hook at test:1") && e.to_string().contains("too deep"),
            "{e}"
        );

        let mut h = hooks("let n = 0; loop { n += 1; }");
        let e = view_call(&mut h).unwrap_err();
        assert!(matches!(script_error(&e), ScriptError::Run { .. }), "{e}");

        // The failing line and column in the file (origin `test:1` is the code's first line),
        // once, not rhai's position within the code as well.
        let mut h = hooks("let a = 1.0;\n  let b = a * \"x\";");
        let e = view_call(&mut h).unwrap_err().to_string();
        assert!(
            e.contains("hook at test:2:13: Function not found: *"),
            "{e}"
        );
        assert!(!e.contains("position"), "{e}");
    }
}
