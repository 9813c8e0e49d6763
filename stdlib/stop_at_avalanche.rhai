// End the current stage at the first internal avalanche, seen as a base-force peak above twice
// the stage's running mean (paper fig. 2). Use: hook on_sample every 100 steps in lower = rhai "std/stop_at_avalanche.rhai"
if base_normal > 2.0 * base_normal_mean {
    mark("avalanche");
    end_stage();
}
