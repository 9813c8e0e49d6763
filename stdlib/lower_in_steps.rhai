// Lower the base in steps: move at the paper's speed for half of each period, rest for the
// other half. Use in a stage:  hook on_sample every 100 steps = rhai "std/lower_in_steps.rhai"
let period = 0.2; // s
if (time % period) < 0.5 * period {
    set_base_velocity(-0.0443);
} else {
    set_base_velocity(0.0);
}
