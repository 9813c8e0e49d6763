// silo-cuda kernels: the engine's physics on the GPU, in float64.
//
// Each device function mirrors a Rust function of silo-dem expression for expression (named
// in its comment). Compiled by NVRTC with --fmad=false, so no multiply–add is contracted and
// the arithmetic is the CPU backend's, operation for operation: trajectories agree bitwise.
//
// Layout (n grains of all silos in one set of arrays):
//   pred      [6n]  per grain (x, z, v_px, v_pz, w_p, R) at t+dt (two buffers, ping-pong)
//   vel [3n], acc [3n], theta [n], inv_mass [n], inv_inertia [n], ref_pos [2n]
//   Between steps the current centres r(t) are the (x, z) of the predictor buffer read by the
//   last step (its pred_in), so no separate position array is kept.
//   ids, zeta [SLOTS*n] slot-major (slot k of grain i at k*n + i); len [n]
//   wall_zeta [3n] wall-major (left, right, base)
//   cells: per silo a grid of nx*nz cells from cell0; cell_count [cells], cell_items [cells*CAP]
//   records: slot_force [2*SLOTS*n] ((k*n+i)*2: F_x, F_z), wall_force [6n] ((w*n+i)*2: f_n, f_s)

// SLOTS, CELL_CAP, MAX_CUTS and SILO_PARAMS_SIZE come from the Rust side as -D options
// (kernels.rs: silo_dem::neighbor::SLOTS and silo-cuda's constants), so the two cannot drift.
#if !defined(SLOTS) || !defined(CELL_CAP) || !defined(MAX_CUTS) || !defined(SILO_PARAMS_SIZE) || !defined(GATHER_AHEAD) || !defined(STEP_VECTOR) || !defined(STEP_PDL) || !defined(STEP_HOIST) || !defined(STEP_PREFETCH)
#error "compile through silo_cuda::kernels::compile_ptx, which passes the shared constants"
#endif

// Mirrors silo_cuda::SiloParams (#[repr(C)]).
struct Silo {
    double width, base_z0, base_v, gravity;
    double k_n, k_s, gamma_n, gamma_s, mu, mu_w;
    double cell_w, cell_h, z_lo, skin, half_skin2;
    long long base_step0;
    int nx, nz, cell0, grain0, count, active;  // active = 0: the silo is no longer stepped
    int cap, index;                            // cap: silo_plan::CapRule::code(); index: the silo's own
};
static_assert(sizeof(Silo) == SILO_PARAMS_SIZE, "struct Silo and silo_cuda::SiloParams differ in size");

// STEP_MAXNREG (SILO_CUDA_MAXREG, -D from the Rust side; 0 = the compiler's choice): a cap on
// the registers of dem_step and dem_build, so that more warps fit on a multiprocessor to hide
// the latency of the neighbour gathers (at the price of spills). Register allocation does not
// change the arithmetic.
#if defined(STEP_MAXNREG) && STEP_MAXNREG > 0
#define STEP_REGS __maxnreg__(STEP_MAXNREG)
#else
#define STEP_REGS
#endif

// STEP_VECTOR (SILO_CUDA_GATHER=vector, ahead; -D from the Rust side): the per-step kernels'
// pointers __restrict__ (see dem_step) and predictor rows read as 16-byte loads (ldrow). 0: plain
// pointers and scalar loads. Only the order and width of memory operations change.
#if STEP_VECTOR
#define RS __restrict__
#else
#define RS
#endif

// STEP_PREFETCH (SILO_CUDA_PREFETCH, -D from the Rust side): dem_step, at its top, asks for the
// lines it will read later without waiting for them: its first PREFETCH_SLOTS list slots' ids
// and ζ into L1 (slot-major, a line a slot a warp; each slot's id is the first of the slot's two
// dependent loads), and its own velocity, acceleration, θ, 1/m, 1/I and reference position into
// L2 (read after the force loop). A prefetch holds no register and changes no value: the same
// bits, only where the later loads find their lines. (Prefetching the partner rows of those
// slots as well, once their ids had come, measured slower: docs/performance.md.)
#define PREFETCH_SLOTS 5
__device__ __forceinline__ void prefetch_l1(const void* p) {
#if defined(__CUDA_ARCH__)
    asm volatile("prefetch.global.L1 [%0];" ::"l"(p));
#endif
}
__device__ __forceinline__ void prefetch_l2(const void* p) {
#if defined(__CUDA_ARCH__)
    asm volatile("prefetch.global.L2 [%0];" ::"l"(p));
#endif
}

// Error records: ERR_KINDS words a silo (silo s's at ERR_KINDS * s.index), one a kind of error.
// Each holds, of the errors of its kind in its silo, the earliest step and at that step the
// lowest grain, as one 64-bit word (step << 32 | grain: one atomicMin keeps both); all ones when
// clear. Every error is labelled with the step of the launch that finds it (a rebuild at the
// start of step S, like the CPU's, with S), so a batch of steps S0 … S1 has found every error of
// those steps when it ends, and what is reported does not depend on where batches end.
typedef unsigned long long ErrorWord;
#define ERR_KINDS 5
#define ERR_NON_FINITE 0
#define ERR_NEIGHBOURS 1
#define ERR_CELL 2
#define ERR_ESCAPED 3
#define ERR_TOO_FAST 4

// Records an error of `kind` of grain i (of silo s) at `step` (steps past 2^32 - 1 are kept as
// 2^32 - 1).
__device__ __forceinline__ void report_error(ErrorWord* errors, const Silo& s, int kind, long long step, int i) {
    const ErrorWord at = step < 0 ? 0ull : (step > 0xffffffffll ? 0xffffffffull : (ErrorWord)step);
    atomicMin(&errors[ERR_KINDS * s.index + kind], (at << 32) | (ErrorWord)(unsigned)i);
}

// STEP_PDL (SILO_CUDA_PDL, -D from the Rust side): programmatic dependent launch of the per-step
// kernels (dem_build, dem_step and its lanes variants, dem_bin_due, dem_step_fused and its
// variants; sm_90). Such a launch may start while the previous kernel of the stream is still
// running; griddepcontrol.wait holds every thread, before it touches memory, until
// that kernel has completed and its writes are visible, and launch_dependents then lets the next
// step's blocks be scheduled while this one runs (they wait in turn). Only when the kernels start
// changes, never what they read: the same bits. 0: neither instruction is compiled in.
__device__ __forceinline__ void pdl_enter() {
#if STEP_PDL && defined(__CUDA_ARCH__) && __CUDA_ARCH__ >= 900
    asm volatile("griddepcontrol.wait;" ::: "memory");
    asm volatile("griddepcontrol.launch_dependents;" ::: "memory");
#endif
}

// Loads of data that other blocks write within one launch (predictor rows, cell grids, flags).
// CG = false: plain loads, for the per-step kernels (a kernel boundary orders everything).
// CG = true: ld.global.cg (cached in L2 only), for dem_steps_coop, where such data is written
// by other blocks between two grid barriers of the same launch and a stale L1 line must never
// be read. The arithmetic is the same either way.
template <bool CG> __device__ __forceinline__ double ldd(const double* p) {
    if constexpr (CG) return __ldcg(p);
    else return *p;
}
template <bool CG> __device__ __forceinline__ int ldi(const int* p) {
    if constexpr (CG) return __ldcg(p);
    else return *p;
}

// A grain's 48-byte predictor row (x, z, v_x, v_z, ω, R): with STEP_VECTOR three 16-byte loads
// (rows start 16-byte aligned: 6 doubles each from an allocation's start), half the load
// instructions of six scalar loads; the same values either way.
struct Row { double x, z, vx, vz, w, r; };
template <bool CG> __device__ __forceinline__ Row ldrow(const double* p) {
#if STEP_VECTOR
    const double2* q = reinterpret_cast<const double2*>(p);
    double2 a, b, c;
    if constexpr (CG) { a = __ldcg(q); b = __ldcg(q + 1); c = __ldcg(q + 2); }
    else { a = q[0]; b = q[1]; c = q[2]; }
    return Row{a.x, a.y, b.x, b.y, c.x, c.y};
#else
    return Row{ldd<CG>(p), ldd<CG>(p + 1), ldd<CG>(p + 2), ldd<CG>(p + 3), ldd<CG>(p + 4), ldd<CG>(p + 5)};
#endif
}

// mirrors silo_dem::contact::normal_force
__device__ __forceinline__ double normal_force(double k_n, double gamma_n, double xi, double xi_dot) {
    double f = k_n * xi + gamma_n * xi_dot;
    return f > 0.0 ? f : 0.0;
}

// mirrors silo_dem::contact::tangential_force; cap is silo_plan::CapRule::code()
// (0 stop, 1 clamp, 2 freeze)
__device__ __forceinline__ double tangential_force(double k_s, double gamma_s, double mu, int cap, double f_n,
                                                   double v_s, double* zeta, double dt) {
    double z = *zeta;
    double coulomb = mu * f_n;
    bool below_cap = fabs(z) * k_s < coulomb;
    double zeta_dot;
    if (cap == 0) zeta_dot = (below_cap || z * v_s < 0.0) ? v_s : 0.0;
    else if (cap == 2) zeta_dot = below_cap ? v_s : 0.0;
    else zeta_dot = v_s;
    z = z + zeta_dot * dt;
    if (cap == 1 && fabs(z) * k_s > coulomb) z = copysign(coulomb / k_s, z);
    *zeta = z;
    double spring = fabs(k_s * z + gamma_s * zeta_dot);
    double mag = spring < coulomb ? spring : coulomb;
    return z == 0.0 ? 0.0 : -copysign(mag, z);
}

// mirrors silo_dem::contact::grain_contact
__device__ __forceinline__ bool grain_contact(const Silo& s, double dt, double dx, double dz, double dvx,
                                              double dvz, double w_a, double w_b, double r_a, double r_b,
                                              double* zeta, double* f_n, double* f_s, double* nx, double* nz) {
    double d2 = dx * dx + dz * dz;
    double reach = r_a + r_b;
    if (d2 >= reach * reach) return false;
    double d = sqrt(d2);
    double xi = reach - d;
    if (xi <= 0.0 || d == 0.0) return false;
    double inv_d = 1.0 / d;
    *nx = dx * inv_d;
    *nz = dz * inv_d;
    double xi_dot = dvx * *nx + dvz * *nz;
    double v_s = (dvz * *nx - dvx * *nz) + (w_a * r_a + w_b * r_b);
    *f_n = normal_force(s.k_n, s.gamma_n, xi, xi_dot);
    *f_s = tangential_force(s.k_s, s.gamma_s, s.mu, s.cap, *f_n, v_s, zeta, dt);
    return true;
}

// mirrors silo_dem::contact::wall_contact
__device__ __forceinline__ bool wall_contact(const Silo& s, double dt, double gap, double vn, double vt,
                                             double w, double r, double* zeta, double* f_n, double* f_s) {
    double xi = r - gap;
    if (xi <= 0.0) return false;
    *f_n = normal_force(s.k_n, s.gamma_n, xi, vn);
    *f_s = tangential_force(s.k_s, s.gamma_s, s.mu_w, s.cap, *f_n, vt + w * r, zeta, dt);
    return true;
}

// mirrors silo_dem::integrator::predict (the position part): r + v dt + ½ a dt²
__device__ __forceinline__ double predict_r(double r, double v, double a, double dt) {
    return r + v * dt + 0.5 * a * dt * dt;
}

// mirrors silo_dem::integrator::predict (the velocity part): v + a dt
__device__ __forceinline__ double predict_v(double v, double a, double dt) {
    return v + a * dt;
}

// mirrors silo_dem::integrator::correct: v + ½ (a_old + a_new) dt
__device__ __forceinline__ double correct_v(double v, double a_old, double a_new, double dt) {
    return v + 0.5 * (a_old + a_new) * dt;
}

// mirrors silo_dem::state::BaseMotion::height
__device__ __forceinline__ double base_height(const Silo& s, long long step, double dt) {
    return s.base_z0 + s.base_v * ((double)(step - s.base_step0) * dt);
}

// mirrors silo_dem::cpu::ForceInputs::grain: force and torque on grain i, grain contacts in slot
// order, then left wall, right wall, base. `update` writes the history; `record` the forces.
template <bool CG>
__device__ __forceinline__ void grain_forces(const Silo& s, int n, int i, const double* pred,
                                             const unsigned* ids, const unsigned* len, double* zeta,
                                             double* wall_zeta, double base_z, double dt_hist, bool update,
                                             bool record, double* slot_force, double* wall_force,
                                             double* out) {
    const Row me = ldrow<CG>(pred + 6 * (size_t)i);
    const double px = me.x, pz = me.z, vx = me.vx, vz = me.vz, w = me.w, ri = me.r;
    double fx = 0.0, fz = 0.0, tq = 0.0;
    unsigned l = len[i];
#if GATHER_AHEAD
    // The next slot's partner row and ζ are loaded before this slot is evaluated, so that their
    // latency overlaps the arithmetic (more registers a thread: small systems, where latency
    // rather than bandwidth limits; SILO_CUDA_GATHER).
    Row q_next;
    double z_next = 0.0;
    if (l > 0) {
        q_next = ldrow<CG>(pred + 6 * (size_t)ids[i]);
        z_next = zeta[i];
    }
#endif
    for (unsigned k = 0; k < l; ++k) {
        size_t slot = (size_t)k * n + i;
#if GATHER_AHEAD
        const Row q = q_next;
        const double z_old = z_next;
        if (k + 1 < l) {
            size_t next = slot + n;
            q_next = ldrow<CG>(pred + 6 * (size_t)ids[next]);
            z_next = zeta[next];
        }
#else
        const Row q = ldrow<CG>(pred + 6 * (size_t)ids[slot]);
        const double z_old = zeta[slot];
#endif
        double z = z_old;
        double f_n, f_s, nx, nz;
        if (grain_contact(s, dt_hist, q.x - px, q.z - pz, vx - q.vx, vz - q.vz, w, q.w, ri, q.r, &z, &f_n, &f_s,
                          &nx, &nz)) {
            double cfx = -f_n * nx - f_s * nz;
            double cfz = -f_n * nz + f_s * nx;
            fx += cfx;
            fz += cfz;
            tq += ri * f_s;
            if (record) { slot_force[2 * slot] = cfx; slot_force[2 * slot + 1] = cfz; }
        } else {
            z = 0.0;
            if (record) { slot_force[2 * slot] = 0.0; slot_force[2 * slot + 1] = 0.0; }
        }
        if (update && z != z_old) zeta[slot] = z;  // most open slots stay 0: skip the store
    }
    // (gap, v·n − v_wall·n, v·t − v_wall·t) for left (n = −x), right (n = +x), base (n = −z)
    double gaps[3] = {px, s.width - px, pz - base_z};
    double vns[3] = {-vx, vx, -(vz - s.base_v)};
    double vts[3] = {-vz, vz, vx};
    for (int k = 0; k < 3; ++k) {
        size_t slot = (size_t)k * n + i;
        double f_n = 0.0, f_s = 0.0;
        // A grain more than a skin away from a wall touched it neither now nor at the previous
        // step (no grain moves half a skin in one step: dem_step enforces it, as the CPU's
        // fused_pass does), so its ζ is 0 and stays 0 — the CPU computes that same 0. Skipping
        // the wall saves its memory traffic.
        if (gaps[k] >= ri + s.skin) {
            if (record) { wall_force[2 * slot] = 0.0; wall_force[2 * slot + 1] = 0.0; }
            continue;
        }
        const double z_wall = wall_zeta[slot];
        double z = z_wall;
        if (wall_contact(s, dt_hist, gaps[k], vns[k], vts[k], w, ri, &z, &f_n, &f_s)) {
            // mirrors silo_dem::contact::wall_force_vector
            double wx = k == 0 ? f_n : (k == 1 ? -f_n : f_s);
            double wz = k == 0 ? -f_s : (k == 1 ? f_s : f_n);
            fx += wx;
            fz += wz;
            tq += ri * f_s;
        } else {
            z = 0.0;
        }
        if (update && z != z_wall) wall_zeta[slot] = z;
        if (record) { wall_force[2 * slot] = f_n; wall_force[2 * slot + 1] = f_s; }
    }
    out[0] = fx;
    out[1] = fz;
    out[2] = tq;
}

// Cell of a centre in its silo's grid, clamped to the grid (clamping only adds candidates).
__device__ __forceinline__ int cell_of(const Silo& s, double x, double z, int* cx, int* cz) {
    int ix = (int)floor(x / s.cell_w);
    int iz = (int)floor((z - s.z_lo) / s.cell_h);
    ix = ix < 0 ? 0 : (ix >= s.nx ? s.nx - 1 : ix);
    iz = iz < 0 ? 0 : (iz >= s.nz ? s.nz - 1 : iz);
    *cx = ix;
    *cz = iz;
    return s.cell0 + iz * s.nx + ix;
}

// Bins grain i's centre (x, z) into the grid; `step` labels a full cell.
__device__ __forceinline__ void bin_grain(const Silo& s, int i, long long step, double x, double z, int* cell_count,
                                          int* cell_items, ErrorWord* errors) {
    int cx, cz;
    int c = cell_of(s, x, z, &cx, &cz);
    int at = atomicAdd(&cell_count[c], 1);
    if (at < CELL_CAP) cell_items[c * CELL_CAP + at] = i;
    else report_error(errors, s, ERR_CELL, step, i);
}

// bin_grain without the full cell's report (dem_steps_persist_*, whose rebuild reports a full cell
// itself: persist_cell_check).
__device__ __forceinline__ void bin_quiet(const Silo& s, int i, double x, double z, int* cell_count, int* cell_items) {
    int cx, cz;
    int c = cell_of(s, x, z, &cx, &cz);
    int at = atomicAdd(&cell_count[c], 1);
    if (at < CELL_CAP) cell_items[c * CELL_CAP + at] = i;
}

// finish_grain's reads of grain i other than its force, made when finish_core asks for each
// (finish_grain) or made earlier and held (FinishHeld, SILO_CUDA_HOIST): only when the loads
// are issued differs, never the values or the arithmetic.
template <bool CG>
struct FinishLoads {
    int i;
    const double *pred_in, *vel, *acc, *theta, *inv_mass, *inv_inertia, *ref_pos;
    __device__ __forceinline__ double im() const { return inv_mass[i]; }
    __device__ __forceinline__ double ii() const { return inv_inertia[i]; }
    __device__ __forceinline__ double v(int d) const { return vel[3 * i + d]; }
    __device__ __forceinline__ double a(int d) const { return acc[3 * i + d]; }
    __device__ __forceinline__ double th() const { return theta[i]; }
    // the predictor row's x, z and R (its fields 0, 1 and 5)
    __device__ __forceinline__ double row(int f) const { return ldd<CG>(pred_in + 6 * (size_t)i + f); }
    __device__ __forceinline__ double ref(int d) const { return ref_pos[2 * i + d]; }
    __device__ __forceinline__ void keep(const double*, const double*, double, const Row&) const {}
};

// The rest of a step of grain i once its force and torque f are known (mirrors the end of
// silo_dem::cpu::CpuBackend::fused_pass): corrector, then the predictor of the following step
// into pred_out, which is also binned into the next cell grid when `bin`. `in` gives what is
// read of grain i (FinishLoads, FinishHeld). Returns whether it flagged a rebuild (set
// *rebuild_flag). `store_own` false: grain i's velocity, acceleration and θ are left unwritten
// (dem_steps_persist_* with DEFER, which carries them and writes them at its last step).
template <typename In>
__device__ __forceinline__ bool finish_core(const Silo& s, int i, long long step, double dt, const double f[3],
                                            const In& in, double* pred_out, double* vel, double* acc,
                                            double* theta, int* cell_count_out, int* cell_items_out,
                                            int* rebuild_flag, ErrorWord* errors, bool bin,
                                            bool store_own = true) {
    double im = in.im();
    double a_new[3] = {f[0] * im, f[1] * im - s.gravity, f[2] * in.ii()};
    double v[3] = {in.v(0), in.v(1), in.v(2)};
    double a[3] = {in.a(0), in.a(1), in.a(2)};
    // silo_dem::integrator::predict (θ) and ::correct
    const double th_new = predict_r(in.th(), v[2], a[2], dt);
    if (store_own) theta[i] = th_new;
    for (int d = 0; d < 3; ++d) {
        v[d] = correct_v(v[d], a[d], a_new[d], dt);
        a[d] = a_new[d];
        if (store_own) {
            vel[3 * i + d] = v[d];
            acc[3 * i + d] = a[d];
        }
    }
    double r0 = in.row(0), r1 = in.row(1), r5 = in.row(5);
    double x = predict_r(r0, v[0], a[0], dt);
    double vx = predict_v(v[0], a[0], dt);
    double z = predict_r(r1, v[1], a[1], dt);
    double vz = predict_v(v[1], a[1], dt);
    double* o = pred_out + 6 * (size_t)i;
    o[0] = x;
    o[1] = z;
    o[2] = vx;
    o[3] = vz;
    const double w_next = predict_v(v[2], a[2], dt);
    o[4] = w_next;
    o[5] = r5;
    in.keep(v, a, th_new, Row{x, z, vx, vz, w_next, r5});
    double dx = x - in.ref(0), dz = z - in.ref(1);
    double d2 = dx * dx + dz * dz;
    bool flagged = false;
    if (isfinite(d2) && isfinite(a_new[2]) && isfinite(vz)) {
        if (d2 > s.half_skin2) {
            *rebuild_flag = 1;
            flagged = true;
        }
        double sx = x - r0, sz = z - r1;
        if (sx * sx + sz * sz > s.half_skin2) report_error(errors, s, ERR_TOO_FAST, step, i);
        if (bin) bin_grain(s, i, step, x, z, cell_count_out, cell_items_out, errors);
    } else {
        report_error(errors, s, ERR_NON_FINITE, step, i);
    }
    return flagged;
}

// finish_core with grain i's reads made where it makes them.
template <bool CG>
__device__ __forceinline__ void finish_grain(const Silo& s, int i, long long step, double dt, const double f[3],
                                             const double* pred_in, double* pred_out, double* vel, double* acc,
                                             double* theta, const double* inv_mass, const double* inv_inertia,
                                             const double* ref_pos, int* cell_count_out, int* cell_items_out,
                                             int* rebuild_flag, ErrorWord* errors, bool bin) {
    const FinishLoads<CG> in{i, pred_in, vel, acc, theta, inv_mass, inv_inertia, ref_pos};
    finish_core(s, i, step, dt, f, in, pred_out, vel, acc, theta, cell_count_out, cell_items_out, rebuild_flag,
                errors, bin);
}

// finish_core's reads of grain i made ahead (SILO_CUDA_HOIST, and always in dem_steps_persist_l2
// and _l4): at the top of the step kernel, with the grain's own row, so that they are in flight
// with the list's loads. `keep` (finish_core, at its end) replaces them with the step's results,
// which are the next step's reads of grain i, and holds the predictor row it wrote in `next`:
// dem_steps_persist_* carries them across steps (the fused kernels never read them again, so the
// compiler drops it there).
struct FinishHeld {
    mutable double im_, ii_, v_[3], a_[3], th_, row_[3], ref_[2];
    mutable Row next;
    __device__ __forceinline__ void load(int i, const Row& me, const double* vel, const double* acc,
                                         const double* theta, const double* inv_mass, const double* inv_inertia,
                                         const double* ref_pos) {
        im_ = inv_mass[i];
        ii_ = inv_inertia[i];
        for (int d = 0; d < 3; ++d) { v_[d] = vel[3 * i + d]; a_[d] = acc[3 * i + d]; }
        th_ = theta[i];
        row_[0] = me.x;
        row_[1] = me.z;
        row_[2] = me.r;
        ref_[0] = ref_pos[2 * i];
        ref_[1] = ref_pos[2 * i + 1];
    }
    __device__ __forceinline__ double im() const { return im_; }
    __device__ __forceinline__ double ii() const { return ii_; }
    __device__ __forceinline__ double v(int d) const { return v_[d]; }
    __device__ __forceinline__ double a(int d) const { return a_[d]; }
    __device__ __forceinline__ double th() const { return th_; }
    __device__ __forceinline__ double row(int f) const { return f == 0 ? row_[0] : (f == 1 ? row_[1] : row_[2]); }
    __device__ __forceinline__ double ref(int d) const { return ref_[d]; }
    __device__ __forceinline__ void keep(const double* v, const double* a, double th, const Row& row) const {
        for (int d = 0; d < 3; ++d) { v_[d] = v[d]; a_[d] = a[d]; }
        th_ = th;
        row_[0] = row.x;
        row_[1] = row.z;
        row_[2] = row.r;
        next = row;
    }
};

// One step of eq. 8 for grain i (mirrors silo_dem::cpu::CpuBackend::fused_pass): forces at
// (r(t+dt), v_p), corrector, then the predictor of the following step into pred_out, which is
// also binned into the next cell grid. `step` is the step being completed.
template <bool CG>
__device__ __forceinline__ void step_grain(const Silo& s, int n, int i, long long step, double dt,
                                           const double* pred_in, double* pred_out, double* vel, double* acc,
                                           double* theta, const double* inv_mass, const double* inv_inertia,
                                           const double* ref_pos, const unsigned* ids, const unsigned* len,
                                           double* zeta, double* wall_zeta, int* cell_count_out,
                                           int* cell_items_out, int* rebuild_flag, ErrorWord* errors, bool record,
                                           bool bin, double* slot_force, double* wall_force) {
    double base_z = base_height(s, step, dt);
    double f[3];
    grain_forces<CG>(s, n, i, pred_in, ids, len, zeta, wall_zeta, base_z, dt, true, record, slot_force,
                     wall_force, f);
    finish_grain<CG>(s, i, step, dt, f, pred_in, pred_out, vel, acc, theta, inv_mass, inv_inertia, ref_pos,
                     cell_count_out, cell_items_out, rebuild_flag, errors, bin);
}

// One list slot of grain i (its `k`-th, ζ `z_old`, partner row q), evaluated by the lane of
// lanes_forces that holds it: the contact's force and torque into (cx, cz, ct) and `hit` when
// the grains touch, ζ and the slot's record written as grain_forces writes them.
__device__ __forceinline__ double lane_slot(const Silo& s, int n, int i, unsigned k, const Row& me, const Row& q,
                                          double z_old, double dt_hist, bool record, double* zeta,
                                          double* slot_force, double* cx, double* cz, double* ct, bool* hit) {
    const size_t slot = (size_t)k * n + i;
    double z = z_old;
    double f_n, f_s, nx, nz;
    if (grain_contact(s, dt_hist, q.x - me.x, q.z - me.z, me.vx - q.vx, me.vz - q.vz, me.w, q.w, me.r, q.r, &z,
                      &f_n, &f_s, &nx, &nz)) {
        *cx = -f_n * nx - f_s * nz;
        *cz = -f_n * nz + f_s * nx;
        *ct = me.r * f_s;
        *hit = true;
        if (record) { slot_force[2 * slot] = *cx; slot_force[2 * slot + 1] = *cz; }
    } else {
        z = 0.0;
        if (record) { slot_force[2 * slot] = 0.0; slot_force[2 * slot + 1] = 0.0; }
    }
    if (z != z_old) zeta[slot] = z;
    return z;
}

// Wall k (0 left, 1 right, 2 base) of grain i, evaluated by the lane of lanes_forces that holds
// it, as grain_forces does; `z_wall` is loaded by `load` only when the grain is within a skin of
// the wall (grain_forces' skip), so that its latency is the caller's choice; the ζ it leaves in
// wall_zeta goes to *z_kept too (untouched when skipped: wall_zeta is not written then either).
template <typename LoadZ>
__device__ __forceinline__ void lane_wall(const Silo& s, int n, int i, int k, const Row& me, double base_z,
                                          double dt_hist, bool record, double* wall_zeta, double* wall_force,
                                          LoadZ load, double* wx, double* wz, double* wt, bool* hit,
                                          double* z_kept) {
    const size_t slot = (size_t)k * n + i;
    // grain_forces' gaps[k], vns[k], vts[k], selected (k is not known at compile time)
    const double gap = k == 0 ? me.x : (k == 1 ? s.width - me.x : me.z - base_z);
    const double vn = k == 0 ? -me.vx : (k == 1 ? me.vx : -(me.vz - s.base_v));
    const double vt = k == 0 ? -me.vz : (k == 1 ? me.vz : me.vx);
    double f_n = 0.0, f_s = 0.0;
    if (gap >= me.r + s.skin) {
        if (record) { wall_force[2 * slot] = 0.0; wall_force[2 * slot + 1] = 0.0; }
    } else {
        const double z_wall = load();
        double z = z_wall;
        if (wall_contact(s, dt_hist, gap, vn, vt, me.w, me.r, &z, &f_n, &f_s)) {
            *wx = k == 0 ? f_n : (k == 1 ? -f_n : f_s);
            *wz = k == 0 ? -f_s : (k == 1 ? f_s : f_n);
            *wt = me.r * f_s;
            *hit = true;
        } else {
            z = 0.0;
        }
        if (z != z_wall) wall_zeta[slot] = z;
        *z_kept = z;
        if (record) { wall_force[2 * slot] = f_n; wall_force[2 * slot + 1] = f_s; }
    }
}

// The walls of lanes_forces, wall k by lane k % LANES (its r-th): each lane's results into
// (wxs, wzs, wts, whit)[r]; `zw(r, k)` gives the ζ of the lane's r-th wall, k, when it is needed;
// the ζ each evaluated wall leaves goes to kept[r] (lane_wall's z_kept).
template <int LANES, int RW, typename ZetaOf>
__device__ __forceinline__ void lanes_walls(const Silo& s, int n, int i, int lane, const Row& me, double base_z,
                                            double dt_hist, bool record, double* wall_zeta, double* wall_force,
                                            ZetaOf zw, double (&wxs)[RW], double (&wzs)[RW], double (&wts)[RW],
                                            bool (&whit)[RW], double (&kept)[RW]) {
#pragma unroll
    for (int r = 0; r < RW; ++r) {
        const int k = r * LANES + lane;
        whit[r] = false;
        wxs[r] = wzs[r] = wts[r] = 0.0;
        if (k < 3)
            lane_wall(s, n, i, k, me, base_z, dt_hist, record, wall_zeta, wall_force, [&] { return zw(r, k); },
                      &wxs[r], &wzs[r], &wts[r], &whit[r], &kept[r]);
    }
}

// The sums of lanes_forces, in grain_forces' order (slots ascending, then left wall, right
// wall, base), by every lane of the group, of real contacts only.
template <int LANES, int R, int RW>
__device__ __forceinline__ void lanes_sum(unsigned gmask, unsigned l, const double (&cx)[R], const double (&cz)[R],
                                          const double (&ct)[R], const bool (&hit)[R], const double (&wxs)[RW],
                                          const double (&wzs)[RW], const double (&wts)[RW], const bool (&whit)[RW],
                                          double* out) {
    double fx = 0.0, fz = 0.0, tq = 0.0;
#pragma unroll
    for (int r = 0; r < R; ++r) {
        if ((unsigned)(r * LANES) >= l) break;  // the same for the whole group
#pragma unroll
        for (int j = 0; j < LANES; ++j) {
            const double a = __shfl_sync(gmask, cx[r], j, LANES);
            const double b = __shfl_sync(gmask, cz[r], j, LANES);
            const double c = __shfl_sync(gmask, ct[r], j, LANES);
            const bool h = __shfl_sync(gmask, (int)hit[r], j, LANES) != 0;
            if ((unsigned)(r * LANES + j) < l && h) { fx += a; fz += b; tq += c; }
        }
    }
#pragma unroll
    for (int k = 0; k < 3; ++k) {
        const int r = k / LANES, j = k % LANES;
        const double a = __shfl_sync(gmask, wxs[r], j, LANES);
        const double b = __shfl_sync(gmask, wzs[r], j, LANES);
        const double c = __shfl_sync(gmask, wts[r], j, LANES);
        const bool h = __shfl_sync(gmask, (int)whit[r], j, LANES) != 0;
        if (h) { fx += a; fz += b; tq += c; }
    }
    out[0] = fx;
    out[1] = fz;
    out[2] = tq;
}

// grain_forces with LANES threads per grain (a group of LANES consecutive lanes of one warp;
// `lane` its rank): slot k is evaluated by lane k % LANES, wall w by lane w % LANES, all at
// once; then every lane of the group adds the contributions in grain_forces' order (slots in
// ascending order, then left wall, right wall, base), passed round the group by warp shuffles,
// and only those of real contacts, as grain_forces does. The same operations on the same
// values in the same order: the same bits. Each slot's and wall's history and records are
// written by the lane that evaluated it.
template <int LANES>
__device__ __forceinline__ void lanes_forces(const Silo& s, int n, int i, int lane, unsigned gmask,
                                             const double* pred, const unsigned* ids, const unsigned* len,
                                             double* zeta, double* wall_zeta, double base_z, double dt_hist,
                                             bool record, double* slot_force, double* wall_force, double* out) {
    constexpr int R = (SLOTS + LANES - 1) / LANES;
    const Row me = ldrow<false>(pred + 6 * (size_t)i);
    const unsigned l = len[i];
    double cx[R], cz[R], ct[R];
    bool hit[R];
#pragma unroll
    for (int r = 0; r < R; ++r) {
        const unsigned k = (unsigned)(r * LANES + lane);
        hit[r] = false;
        cx[r] = cz[r] = ct[r] = 0.0;
        if (k < l) {
            const size_t slot = (size_t)k * n + i;
            const Row q = ldrow<false>(pred + 6 * (size_t)ids[slot]);
            lane_slot(s, n, i, k, me, q, zeta[slot], dt_hist, record, zeta, slot_force, &cx[r], &cz[r], &ct[r],
                      &hit[r]);
        }
    }
    // Walls, as in grain_forces, wall k by lane k % LANES.
    constexpr int RW = (3 + LANES - 1) / LANES;
    double wxs[RW], wzs[RW], wts[RW], unused[RW];
    bool whit[RW];
    lanes_walls<LANES>(s, n, i, lane, me, base_z, dt_hist, record, wall_zeta, wall_force,
                       [&](int, int k) { return wall_zeta[(size_t)k * n + i]; }, wxs, wzs, wts, whit, unused);
    lanes_sum<LANES>(gmask, l, cx, cz, ct, hit, wxs, wzs, wts, whit, out);
}

// What grain i's group reads of its list in a step (SILO_CUDA_HOIST; dem_steps_persist_l2/_l4): the length, the ids and ζ
// of this lane's slots and the ζ of this lane's wall, each loaded whether used or not (every
// slot lies within the SLOTS × n arrays), so that all of them are in flight at once at the
// kernel's top, together with the grain's own row, instead of one slot after another; then
// (load_partners) the partner rows of the lane's slots within the list. A rebuild writes the
// list, and all of it is loaded again after it.
template <int LANES>
struct GroupList {
    static constexpr int R = (SLOTS + LANES - 1) / LANES;
    static constexpr int RW = (3 + LANES - 1) / LANES;
    unsigned l;
    unsigned id[R];
    double z[R];
    double zw[RW];
    Row q[R];
};

template <int LANES>
__device__ __forceinline__ void load_group_list(int n, int i, int lane, const unsigned* ids, const unsigned* len,
                                                const double* zeta, const double* wall_zeta,
                                                GroupList<LANES>& g) {
    g.l = len[i];
#pragma unroll
    for (int r = 0; r < GroupList<LANES>::R; ++r) {
        const unsigned k = (unsigned)(r * LANES + lane);
        const size_t slot = (size_t)(k < SLOTS ? k : 0) * n + i;
        g.id[r] = ids[slot];
        g.z[r] = zeta[slot];
    }
#pragma unroll
    for (int r = 0; r < GroupList<LANES>::RW; ++r) {
        const int k = r * LANES + lane;
        g.zw[r] = wall_zeta[(size_t)(k < 3 ? k : 0) * n + i];
    }
}

// The partner rows of the lane's slots within the list that load_group_list loaded (ids of a
// list are always grains of the ensemble, so these loads may be made before the silo's
// parameters are known).
// CG: through L2 only (dem_steps_persist_*, where the rows were written by other blocks of the
// same launch).
template <int LANES, bool CG = false>
__device__ __forceinline__ void load_partners(int lane, const double* pred, GroupList<LANES>& g) {
#pragma unroll
    for (int r = 0; r < GroupList<LANES>::R; ++r)
        if ((unsigned)(r * LANES + lane) < g.l) g.q[r] = ldrow<CG>(pred + 6 * (size_t)g.id[r]);
}

// lanes_forces on what load_group_list and load_partners loaded. The same evaluation in the
// same order: the same bits. The ζ of each slot and wall it evaluates is left in g (what it wrote
// to zeta and wall_zeta, so that g is the list's state for the next step: dem_steps_persist_*).
template <int LANES>
__device__ __forceinline__ void lanes_forces_hoisted(const Silo& s, int n, int i, int lane, unsigned gmask,
                                                     const Row& me, GroupList<LANES>& g, double* zeta,
                                                     double* wall_zeta, double base_z, double dt_hist, bool record,
                                                     double* slot_force, double* wall_force, double* out) {
    constexpr int R = GroupList<LANES>::R, RW = GroupList<LANES>::RW;
    double cx[R], cz[R], ct[R];
    bool hit[R];
#pragma unroll
    for (int r = 0; r < R; ++r) {
        const unsigned k = (unsigned)(r * LANES + lane);
        hit[r] = false;
        cx[r] = cz[r] = ct[r] = 0.0;
        if (k < g.l)
            g.z[r] = lane_slot(s, n, i, k, me, g.q[r], g.z[r], dt_hist, record, zeta, slot_force, &cx[r], &cz[r],
                               &ct[r], &hit[r]);
    }
    double wxs[RW], wzs[RW], wts[RW];
    bool whit[RW];
    lanes_walls<LANES>(s, n, i, lane, me, base_z, dt_hist, record, wall_zeta, wall_force,
                       [&](int r, int) { return g.zw[r]; }, wxs, wzs, wts, whit, g.zw);
    lanes_sum<LANES>(gmask, g.l, cx, cz, ct, hit, wxs, wzs, wts, whit, out);
}

// The lanes of grain i's group (LANES consecutive lanes of the warp).
template <int LANES>
__device__ __forceinline__ unsigned group_mask() {
    return ((1u << LANES) - 1u) << ((threadIdx.x % 32) / LANES * LANES);
}

// Step `step` of grain i by its group of LANES threads (this one is `lane`): the forces by
// lanes_forces, the rest of the step by the first lane.
template <int LANES>
__device__ __forceinline__ void lanes_step_grain(const Silo& s, int n, int i, int lane, unsigned gmask, long long step,
                                                 double dt,
                                                 const double* pred_in, double* pred_out, double* vel, double* acc,
                                                 double* theta, const double* inv_mass, const double* inv_inertia,
                                                 const double* ref_pos, const unsigned* ids, const unsigned* len,
                                                 double* zeta, double* wall_zeta, int* cell_count_out,
                                                 int* cell_items_out, int* rebuild_flag, ErrorWord* errors, bool record,
                                                 bool bin, double* slot_force, double* wall_force) {
    const double base_z = base_height(s, step, dt);
    double f[3];
    lanes_forces<LANES>(s, n, i, lane, gmask, pred_in, ids, len, zeta, wall_zeta, base_z, dt, record, slot_force,
                        wall_force, f);
    if (lane != 0) return;
    finish_grain<false>(s, i, step, dt, f, pred_in, pred_out, vel, acc, theta, inv_mass, inv_inertia, ref_pos,
                        cell_count_out, cell_items_out, rebuild_flag, errors, bin);
}

// dem_step with LANES threads per grain (SILO_CUDA_LANES): the forces by lanes_forces, the rest
// of the step by the group's first lane. Launched with LANES × n threads.
template <int LANES>
__device__ __forceinline__ void step_lanes(int n, const Silo* RS silos, const int* RS silo_of,
                                           const long long* RS counter, int k_in_batch, double dt,
                                           const double* RS pred_in, double* RS pred_out, double* RS vel,
                                           double* RS acc, double* RS theta, const double* RS inv_mass,
                                           const double* RS inv_inertia, const double* RS ref_pos,
                                           const unsigned* RS ids, const unsigned* RS len, double* RS zeta,
                                           double* RS wall_zeta, int* RS cell_count_out, int* RS cell_items_out,
                                           int* RS rebuild_flag, ErrorWord* RS errors, int record, int bin,
                                           double* RS slot_force, double* RS wall_force) {
    pdl_enter();
    const int t = blockIdx.x * blockDim.x + threadIdx.x;
    const int i = t / LANES, lane = t % LANES;
    // Whole groups leave together (blockDim is a multiple of 32, so a group never straddles a
    // warp), so the shuffles' groups are always complete.
    if (i >= n) return;
    const Silo s = silos[silo_of[i]];
    if (!s.active) return;
    const unsigned gmask = group_mask<LANES>();
    const long long step = *counter + k_in_batch + 1;
    lanes_step_grain<LANES>(s, n, i, lane, gmask, step, dt, pred_in, pred_out, vel, acc, theta, inv_mass,
                            inv_inertia, ref_pos, ids, len, zeta, wall_zeta, cell_count_out, cell_items_out,
                            rebuild_flag, errors, record != 0, bin != 0, slot_force, wall_force);
}

#define DEM_STEP_LANES(NAME, LANES)                                                                              \
    extern "C" __global__ void STEP_REGS NAME(                                                                  \
        int n, const Silo* RS silos, const int* RS silo_of, const long long* RS counter, int k_in_batch,       \
        double dt, const double* RS pred_in, double* RS pred_out, double* RS vel, double* RS acc,              \
        double* RS theta, const double* RS inv_mass, const double* RS inv_inertia, const double* RS ref_pos,   \
        const unsigned* RS ids, const unsigned* RS len, double* RS zeta, double* RS wall_zeta,                 \
        int* RS cell_count_out, int* RS cell_items_out, int* RS rebuild_flag, ErrorWord* RS errors,            \
        int record, int bin, double* RS slot_force, double* RS wall_force) {                                   \
        step_lanes<LANES>(n, silos, silo_of, counter, k_in_batch, dt, pred_in, pred_out, vel, acc, theta,      \
                          inv_mass, inv_inertia, ref_pos, ids, len, zeta, wall_zeta, cell_count_out,           \
                          cell_items_out, rebuild_flag, errors, record, bin, slot_force, wall_force);          \
    }

// One step for every grain; `step` = counter + k + 1 is the step being completed. bin = 0
// (lazy binning, large systems): the new centres are binned by dem_bin_due, only when a rebuild
// is due, instead of at every step.
//
// With STEP_VECTOR every pointer is __restrict__ (RS): no two of them overlap, and what is read here is written by
// no other thread of the launch (the rows read are pred_in, the rows written pred_out), so the
// compiler may load ahead of stores and through the read-only cache. Only the order of memory
// operations changes, never the arithmetic. (dem_steps_coop, which writes in one step what it
// reads in the next, keeps plain pointers.)
extern "C" __global__ void STEP_REGS dem_step(int n, const Silo* RS silos, const int* RS silo_of,
                                    const long long* RS counter, int k_in_batch, double dt,
                                    const double* RS pred_in, double* RS pred_out, double* RS vel, double* RS acc,
                                    double* RS theta, const double* RS inv_mass, const double* RS inv_inertia,
                                    const double* RS ref_pos, const unsigned* RS ids, const unsigned* RS len,
                                    double* RS zeta, double* RS wall_zeta, int* RS cell_count_out,
                                    int* RS cell_items_out, int* RS rebuild_flag, ErrorWord* RS errors, int record,
                                    int bin, double* RS slot_force, double* RS wall_force) {
    pdl_enter();
    int i = blockIdx.x * blockDim.x + threadIdx.x;
    if (i >= n) return;
#if STEP_PREFETCH
    for (int k = 0; k < PREFETCH_SLOTS; ++k) {
        prefetch_l1(ids + (size_t)k * n + i);
        prefetch_l1(zeta + (size_t)k * n + i);
    }
    prefetch_l2(vel + 3 * (size_t)i);
    prefetch_l2(acc + 3 * (size_t)i);
    prefetch_l2(theta + i);
    prefetch_l2(inv_mass + i);
    prefetch_l2(inv_inertia + i);
    prefetch_l2(ref_pos + 2 * (size_t)i);
#endif
    const Silo s = silos[silo_of[i]];
    if (!s.active) return;
    long long step = *counter + k_in_batch + 1;
    step_grain<false>(s, n, i, step, dt, pred_in, pred_out, vel, acc, theta, inv_mass, inv_inertia, ref_pos, ids,
                      len, zeta, wall_zeta, cell_count_out, cell_items_out, rebuild_flag, errors, record != 0,
                      bin != 0, slot_force, wall_force);
}

DEM_STEP_LANES(dem_step_l2, 2)
DEM_STEP_LANES(dem_step_l4, 4)
DEM_STEP_LANES(dem_step_l8, 8)

// Bins the centres in `pred` (used after an upload).
extern "C" __global__ void dem_bin(int n, const Silo* silos, const int* silo_of, const long long* counter,
                                   const double* pred, int* cell_count, int* cell_items, ErrorWord* errors) {
    int i = blockIdx.x * blockDim.x + threadIdx.x;
    if (i >= n) return;
    const Silo s = silos[silo_of[i]];
    bin_grain(s, i, *counter, pred[6 * (size_t)i], pred[6 * (size_t)i + 1], cell_count, cell_items, errors);
}

// Bins the centres in `pred` when `flag` is set (lazy binning: between dem_step, which set the
// flag, and dem_build, which reads the grid; the grid was cleared by the previous dem_build).
// Grains with a non-finite centre are not binned (dem_step reported them).
// `counter` + `k_in_batch` + 1 is the step that flagged the rebuild (labels a full cell).
// (dem_bin_due and dem_build stride over the grains: on a grid of a thread a grain each thread
// takes one, on a smaller one (SILO_CUDA_STRIDE) several, so that a step with nothing due costs
// the launch of a few blocks rather than of one per 128 grains. Each grain's work is the same.)
extern "C" __global__ void dem_bin_due(int n, const Silo* silos, const int* silo_of, const long long* counter,
                                       int k_in_batch, const double* pred, const int* flag, int* cell_count,
                                       int* cell_items, ErrorWord* errors) {
    pdl_enter();
    if (*flag == 0) return;
    const long long step = *counter + k_in_batch + 1;
    for (int i = blockIdx.x * blockDim.x + threadIdx.x; i < n; i += gridDim.x * blockDim.x) {
        const Silo s = silos[silo_of[i]];
        if (!s.active) continue;
        double x = pred[6 * (size_t)i], z = pred[6 * (size_t)i + 1];
        if (isfinite(x) && isfinite(z)) bin_grain(s, i, step, x, z, cell_count, cell_items, errors);
    }
}

// Rebuilds grain i's Verlet list from the cells of `pred`'s centres (mirrors
// silo_dem::neighbor::NeighborList::build: partners within R_i + R_j + skin, ascending, ζ
// carried over). `step` is the step after which the rebuild happens.
template <bool CG>
__device__ __forceinline__ void build_grain(const Silo& s, int n, int i, long long step, double dt,
                                            const double* pred, const int* cell_count, const int* cell_items,
                                            unsigned* ids, unsigned* len, double* zeta, double* ref_pos,
                                            ErrorWord* errors) {
    const double* p = pred + 6 * (size_t)i;
    double px = ldd<CG>(p), pz = ldd<CG>(p + 1), ri = ldd<CG>(p + 5);
    // The rebuild happens at the start of step `step` + 1: the escape test takes the base there,
    // and errors are labelled with it (as silo_dem::cpu::CpuBackend::step_once does).
    const long long at = step + 1;
    double base_z = base_height(s, at, dt);
    if (!(isfinite(px) && isfinite(pz))) {
        report_error(errors, s, ERR_NON_FINITE, at, i);
        return;
    }
    if (px < -ri || px > s.width + ri || pz < base_z - ri) {
        report_error(errors, s, ERR_ESCAPED, at, i);
        return;
    }
    unsigned old_ids[SLOTS];
    double old_z[SLOTS];
    unsigned ol = len[i];
    for (unsigned k = 0; k < ol && k < SLOTS; ++k) {
        old_ids[k] = ids[(size_t)k * n + i];
        old_z[k] = zeta[(size_t)k * n + i];
    }
    unsigned found[SLOTS];
    unsigned count = 0;
    int cx, cz;
    cell_of(s, px, pz, &cx, &cz);
    for (int qz = cz - 1; qz <= cz + 1; ++qz) {
        if (qz < 0 || qz >= s.nz) continue;
        for (int qx = cx - 1; qx <= cx + 1; ++qx) {
            if (qx < 0 || qx >= s.nx) continue;
            int c = s.cell0 + qz * s.nx + qx;
            int m = ldi<CG>(cell_count + c);
            m = m < CELL_CAP ? m : CELL_CAP;
            for (int t = 0; t < m; ++t) {
                unsigned j = (unsigned)ldi<CG>(cell_items + c * CELL_CAP + t);
                if (j == (unsigned)i) continue;
                const double* q = pred + 6 * (size_t)j;
                double dx = ldd<CG>(q) - px, dz = ldd<CG>(q + 1) - pz;
                double reach = ri + ldd<CG>(q + 5) + s.skin;
                if (dx * dx + dz * dz < reach * reach) {
                    if (count < SLOTS) {
                        unsigned at = count;  // insertion keeps the list ascending
                        while (at > 0 && found[at - 1] > j) { found[at] = found[at - 1]; --at; }
                        found[at] = j;
                    }
                    ++count;
                }
            }
        }
    }
    if (count > SLOTS) {
        report_error(errors, s, ERR_NEIGHBOURS, at, i);
        count = SLOTS;
    }
    for (unsigned k = 0; k < count; ++k) {
        double z = 0.0;
        for (unsigned o = 0; o < ol && o < SLOTS; ++o) if (old_ids[o] == found[k]) z = old_z[o];
        ids[(size_t)k * n + i] = found[k];
        zeta[(size_t)k * n + i] = z;
    }
    len[i] = count;
    ref_pos[2 * i] = px;
    ref_pos[2 * i + 1] = pz;
}

// Rebuilds the Verlet lists from the cells of `pred`'s centres when `flag` is set, and clears
// the other cell grid and flag for the step that follows (launched just before it: the rebuild a
// step flags happens at the start of the next, as on the CPU, so that until then the lists stay
// those the step recorded its forces with).
// (Pointers __restrict__ as in dem_step: the grid and flag read are not the ones cleared.)
extern "C" __global__ void STEP_REGS dem_build(int n, const Silo* RS silos, const int* RS silo_of,
                                     const long long* RS counter, int k_in_batch, double dt,
                                     const double* RS pred, const int* RS cell_count, const int* RS cell_items,
                                     int* RS other_cell_count, int total_cells, const int* RS flag,
                                     int* RS other_flag, unsigned* RS ids, unsigned* RS len, double* RS zeta,
                                     double* RS ref_pos, ErrorWord* RS errors) {
    pdl_enter();
    const int t = blockIdx.x * blockDim.x + threadIdx.x, stride = gridDim.x * blockDim.x;
    for (int c = t; c < total_cells; c += stride) other_cell_count[c] = 0;
    if (t == 0) *other_flag = 0;
    if (*flag == 0) return;
    const long long step = *counter + k_in_batch + 1;
    for (int i = t; i < n; i += stride) {
        const Silo s = silos[silo_of[i]];
        if (!s.active) continue;
        build_grain<false>(s, n, i, step, dt, pred, cell_count, cell_items, ids, len, zeta, ref_pos, errors);
    }
}

// dem_build and dem_step of one step in one launch (SILO_CUDA_FUSED): one graph node a step
// instead of two. Grain i's thread first rebuilds i's list if the previous step flagged it (from
// cell grid `cell_count` / `cell_items`, binned by the previous launch), then steps i, binning
// its new centre into grid `cell_count_out` and flagging `flag_out`, and clears a third grid and
// flag (`clear_count`, `clear_flag`, read by the previous launch) for the next launch to bin
// into: the three grids rotate as in dem_steps_coop, across launches instead of grid barriers.
// The rebuild reads only what the previous launch wrote (centres, cells, the flag), the step
// only grain i's own list besides the rows of pred_in, so one launch holds both. The same
// device functions as dem_build + dem_step, in the same order: the same bits.
extern "C" __global__ void STEP_REGS dem_step_fused(
    int n, const Silo* RS silos, const int* RS silo_of, const long long* RS counter, int k_in_batch, double dt,
    const double* RS pred_in, double* RS pred_out, double* RS vel, double* RS acc, double* RS theta,
    const double* RS inv_mass, const double* RS inv_inertia, double* RS ref_pos, unsigned* RS ids,
    unsigned* RS len, double* RS zeta, double* RS wall_zeta, const int* RS cell_count, const int* RS cell_items,
    const int* RS flag, int* RS cell_count_out, int* RS cell_items_out, int* RS flag_out, int* RS clear_count,
    int* RS clear_flag, int total_cells, ErrorWord* RS errors, int record, double* RS slot_force,
    double* RS wall_force) {
    pdl_enter();
    int i = blockIdx.x * blockDim.x + threadIdx.x;
    for (int c = i; c < total_cells; c += gridDim.x * blockDim.x) clear_count[c] = 0;
    if (i == 0) *clear_flag = 0;
    if (i >= n) return;
    const Silo s = silos[silo_of[i]];
    if (!s.active) return;
    long long step = *counter + k_in_batch + 1;
    if (*flag != 0)
        build_grain<false>(s, n, i, step - 1, dt, pred_in, cell_count, cell_items, ids, len, zeta, ref_pos, errors);
    step_grain<false>(s, n, i, step, dt, pred_in, pred_out, vel, acc, theta, inv_mass, inv_inertia, ref_pos, ids,
                      len, zeta, wall_zeta, cell_count_out, cell_items_out, flag_out, errors, record != 0, true,
                      slot_force, wall_force);
}

// dem_step_fused with LANES threads a grain (SILO_CUDA_FUSED=1 with SILO_CUDA_LANES=2|4 or auto):
// the rebuild of grain i (if the previous step flagged one) by the group's first lane, then the
// forces by lanes_forces and the rest of the step by the first lane, as dem_step_l2/_l4; the
// grids rotate as in dem_step_fused. The lanes read the list their first lane has just written:
// __syncwarp orders those writes before the reads within the warp, and ids, len, zeta and ref_pos
// are plain pointers here (written in this launch, so never loaded through the read-only
// cache). Launched with LANES × n threads. The same device functions in the same order as
// dem_build + dem_step_l2/_l4: the same bits.
template <int LANES>
__device__ __forceinline__ void step_fused_lanes(
    int n, const Silo* RS silos, const int* RS silo_of, const long long* RS counter, int k_in_batch, double dt,
    const double* RS pred_in, double* RS pred_out, double* RS vel, double* RS acc, double* RS theta,
    const double* RS inv_mass, const double* RS inv_inertia, double* ref_pos, unsigned* ids, unsigned* len,
    double* zeta, double* RS wall_zeta, const int* RS cell_count, const int* RS cell_items, const int* RS flag,
    int* RS cell_count_out, int* RS cell_items_out, int* RS flag_out, int* RS clear_count, int* RS clear_flag,
    int total_cells, ErrorWord* RS errors, int record, double* RS slot_force, double* RS wall_force) {
    pdl_enter();
    const int t = blockIdx.x * blockDim.x + threadIdx.x;
    for (int c = t; c < total_cells; c += gridDim.x * blockDim.x) clear_count[c] = 0;
    if (t == 0) *clear_flag = 0;
    const int i = t / LANES, lane = t % LANES;
    // Whole groups leave together (as in step_lanes), so the group's barrier and shuffles
    // always find every lane.
    if (i >= n) return;
#if STEP_HOIST
    // Every load of the step that no other load decides is issued here, at once: the silo's
    // index, the step counter and rebuild flag, the grain's own row, its list (length, ids, ζ,
    // the walls' ζ) and what its corrector reads; then the partner rows with the silo's
    // parameters; then the arithmetic: two round trips to memory before the binning's atomic
    // instead of about ten. A rebuild writes the list and the reference position, so they are
    // loaded again after it. The same values and the same arithmetic: the same bits.
    const int si = silo_of[i];
    const long long at = *counter;
    const int rebuild = *flag;
    const Row me = ldrow<false>(pred_in + 6 * (size_t)i);
    GroupList<LANES> g;
    load_group_list<LANES>(n, i, lane, ids, len, zeta, wall_zeta, g);
    load_partners<LANES>(lane, pred_in, g);
    FinishHeld h;
    if (lane == 0) h.load(i, me, vel, acc, theta, inv_mass, inv_inertia, ref_pos);
    const Silo s = silos[si];
    if (!s.active) return;
    const unsigned gmask = group_mask<LANES>();
    const long long step = at + k_in_batch + 1;
    if (rebuild != 0) {
        if (lane == 0)
            build_grain<false>(s, n, i, step - 1, dt, pred_in, cell_count, cell_items, ids, len, zeta, ref_pos,
                               errors);
        __syncwarp(gmask);
        load_group_list<LANES>(n, i, lane, ids, len, zeta, wall_zeta, g);
        load_partners<LANES>(lane, pred_in, g);
        if (lane == 0) { h.ref_[0] = ref_pos[2 * i]; h.ref_[1] = ref_pos[2 * i + 1]; }
    }
    const double base_z = base_height(s, step, dt);
    double f[3];
    lanes_forces_hoisted<LANES>(s, n, i, lane, gmask, me, g, zeta, wall_zeta, base_z, dt, record != 0,
                                slot_force, wall_force, f);
    if (lane != 0) return;
    finish_core(s, i, step, dt, f, h, pred_out, vel, acc, theta, cell_count_out, cell_items_out, flag_out, errors,
                true);
#else
    const Silo s = silos[silo_of[i]];
    if (!s.active) return;
    const unsigned gmask = group_mask<LANES>();
    const long long step = *counter + k_in_batch + 1;
    if (*flag != 0) {
        if (lane == 0)
            build_grain<false>(s, n, i, step - 1, dt, pred_in, cell_count, cell_items, ids, len, zeta, ref_pos,
                               errors);
        __syncwarp(gmask);
    }
    lanes_step_grain<LANES>(s, n, i, lane, gmask, step, dt, pred_in, pred_out, vel, acc, theta, inv_mass,
                            inv_inertia, ref_pos, ids, len, zeta, wall_zeta, cell_count_out, cell_items_out,
                            flag_out, errors, record != 0, true, slot_force, wall_force);
#endif
}

#define DEM_STEP_FUSED_LANES(NAME, LANES)                                                                        \
    extern "C" __global__ void STEP_REGS NAME(                                                                  \
        int n, const Silo* RS silos, const int* RS silo_of, const long long* RS counter, int k_in_batch,       \
        double dt, const double* RS pred_in, double* RS pred_out, double* RS vel, double* RS acc,              \
        double* RS theta, const double* RS inv_mass, const double* RS inv_inertia, double* ref_pos,            \
        unsigned* ids, unsigned* len, double* zeta, double* RS wall_zeta, const int* RS cell_count,            \
        const int* RS cell_items, const int* RS flag, int* RS cell_count_out, int* RS cell_items_out,          \
        int* RS flag_out, int* RS clear_count, int* RS clear_flag, int total_cells, ErrorWord* RS errors,      \
        int record, double* RS slot_force, double* RS wall_force) {                                            \
        step_fused_lanes<LANES>(n, silos, silo_of, counter, k_in_batch, dt, pred_in, pred_out, vel, acc, theta, \
                                inv_mass, inv_inertia, ref_pos, ids, len, zeta, wall_zeta, cell_count,         \
                                cell_items, flag, cell_count_out, cell_items_out, flag_out, clear_count,       \
                                clear_flag, total_cells, errors, record, slot_force, wall_force);              \
    }

DEM_STEP_FUSED_LANES(dem_step_fused_l2, 2)
DEM_STEP_FUSED_LANES(dem_step_fused_l4, 4)
DEM_STEP_FUSED_LANES(dem_step_fused_l8, 8)

// A barrier across all blocks of a cooperative launch (every block resident: the host checks
// the occupancy before it launches). bar[0] counts arrivals, bar[1] is the generation; the
// last block to arrive resets the count and starts the next generation. The fences make every
// write before the barrier visible (at L2) to every block after it.
__device__ __forceinline__ unsigned ld_acquire(const unsigned* p) {
    unsigned v;
    asm volatile("ld.acquire.gpu.global.u32 %0, [%1];" : "=r"(v) : "l"(p) : "memory");
    return v;
}
__device__ __forceinline__ void grid_barrier(unsigned* bar) {
    __syncthreads();
    if (threadIdx.x == 0) {
        unsigned gen = ld_acquire(bar + 1);
        __threadfence();
        if (atomicAdd(bar, 1u) == gridDim.x - 1) {
            atomicExch(bar, 0u);
            __threadfence();
            atomicAdd(bar + 1, 1u);
        } else {
            while (ld_acquire(bar + 1) == gen) {}
        }
        __threadfence();
    }
    __syncthreads();
}

// `steps` steps in one cooperative launch, one thread per grain and one grid barrier per step
// (the same arithmetic as dem_build + dem_step, in the same order: trajectories are bitwise
// those of the per-step kernels). Step j starts, as a per-step launch does, with the rebuild
// the previous step flagged, in the thread of the grain whose list it is; as that rebuild and
// the binning of step j's predictor share one launch, the cell grids rotate over three buffers:
// step j reads grid j % 3 (the centres it starts from, binned by the step before), bins its
// predictor into grid (j + 1) % 3 and clears grid (j + 2) % 3, which step j - 1 read. Grid 0 /
// flag 0 are cells[parity] / flags[parity] (the pending rebuild of the step before the launch),
// grid 1 / flag 1 cells[1 - parity] / flags[1 - parity] (cleared by the host just before the
// launch: a per-step launch leaves it as its rebuild read it), grid 2 / flag 2 the third
// pair. The launch ends with the rebuild its last step flagged pending in grid steps % 3 and
// grid (steps + 1) % 3 clear; the host then renames the three buffers so that they are
// cells[parity'], cells[1 - parity'] and the third, as the per-step kernels expect
// (CudaEnsemble::launch_coop).
extern "C" __global__ void dem_steps_coop(int n, int steps, const Silo* silos, const int* silo_of,
                                          const long long* counter, double dt, double* pred_a, double* pred_b,
                                          double* vel, double* acc, double* theta, const double* inv_mass,
                                          const double* inv_inertia, double* ref_pos, unsigned* ids,
                                          unsigned* len, double* zeta, double* wall_zeta, int* cc0, int* ci0,
                                          int* cc1, int* ci1, int* cc2, int* ci2, int total_cells, int* f0,
                                          int* f1, int* f2, unsigned* bar, ErrorWord* errors, double* slot_force,
                                          double* wall_force) {
    int i = blockIdx.x * blockDim.x + threadIdx.x;
    int threads = gridDim.x * blockDim.x;
    int* cc[3] = {cc0, cc1, cc2};
    int* ci[3] = {ci0, ci1, ci2};
    int* fl[3] = {f0, f1, f2};
    bool on = false;
    Silo s;
    if (i < n) {
        s = silos[silo_of[i]];
        on = s.active != 0;
    }
    long long c0 = *counter;
    for (int j = 0; j < steps; ++j) {
        const double* pin = (j & 1) ? pred_b : pred_a;
        double* pout = (j & 1) ? pred_a : pred_b;
        long long step = c0 + j + 1;
        int g = j % 3, gn = (j + 1) % 3, gc = (j + 2) % 3;
        if (on && ldi<true>(fl[g]) != 0)
            build_grain<true>(s, n, i, step - 1, dt, pin, cc[g], ci[g], ids, len, zeta, ref_pos, errors);
        for (int c = i; c < total_cells; c += threads) cc[gc][c] = 0;
        if (i == 0) *fl[gc] = 0;
        if (on)
            step_grain<true>(s, n, i, step, dt, pin, pout, vel, acc, theta, inv_mass, inv_inertia, ref_pos, ids,
                             len, zeta, wall_zeta, cc[gn], ci[gn], fl[gn], errors, j == steps - 1, true,
                             slot_force, wall_force);
        grid_barrier(bar);
    }
}

// A barrier across all blocks of a cooperative launch that costs one arrival a block: bar[0]
// counts arrivals over the whole launch (the host zeroes it before each launch) and the `k`-th
// barrier waits until k × gridDim.x blocks have arrived. The arrival is a release and the wait an
// acquire at GPU scope, on the first thread of each block; the block barriers before and after
// pass the ordering on to its other threads. No reset and no generation word: one round trip to
// L2 to arrive (fire and forget) and polls until the last block's arrival is seen.
__device__ __forceinline__ void grid_barrier_count(unsigned* bar, unsigned k) {
    __syncthreads();
    if (threadIdx.x == 0) {
#if defined(__CUDA_ARCH__)
        asm volatile("red.release.gpu.global.add.u32 [%0], 1;" ::"l"(bar) : "memory");
#endif
        const unsigned want = k * gridDim.x;
        while (ld_acquire(bar) < want) {}
    }
    __syncthreads();
}

__device__ __forceinline__ unsigned long long ld_acquire_u64(const unsigned long long* p) {
    unsigned long long v;
    asm volatile("ld.acquire.gpu.global.u64 %0, [%1];" : "=l"(v) : "l"(p) : "memory");
    return v;
}

// grid_barrier_count that also carries a vote: whether any thread of any block arrived with
// `flagged` set — the persistent kernel's rebuild flag (SILO_CUDA_PERSIST_SYNC=vote), which so
// reaches every block with the barrier instead of by a load from L2 after it, one round trip
// off every step's chain. bar is two 64-bit words, the `k`-th barrier on word k % 2: each block
// adds 1 (an arrival, low 32 bits) plus 2^32 if any of its threads is flagged (a vote, high 32
// bits) with one reduction (__syncthreads_or) and one release add; thread 0 polls until the
// word holds every arrival of its barriers so far — (k + k % 2) / 2 × gridDim.x — and the
// barrier's vote is whether the votes it holds grew since that word's barrier before
// (`seen`, thread 0's). The word's value then is exact: no block can arrive at barrier k + 2
// before every block has arrived at k + 1, after its read of barrier k. Both halves stay below
// 2^32: at most 2 barriers a step, COOP_STEPS steps a launch, the blocks that fit on a card.
__device__ __forceinline__ bool grid_barrier_vote(unsigned* bar, unsigned k, bool flagged, unsigned (&seen)[2]) {
    __shared__ int vote;
    const int any = __syncthreads_or(flagged ? 1 : 0);
    if (threadIdx.x == 0) {
        unsigned long long* w = reinterpret_cast<unsigned long long*>(bar) + (k & 1);
#if defined(__CUDA_ARCH__)
        const unsigned long long add = 1ull | ((unsigned long long)(any != 0) << 32);
        asm volatile("red.release.gpu.global.add.u64 [%0], %1;" ::"l"(w), "l"(add) : "memory");
#endif
        const unsigned want = ((k + (k & 1)) >> 1) * gridDim.x;
        unsigned long long v;
        do {
            v = ld_acquire_u64(w);
        } while ((unsigned)v < want);
        const unsigned votes = (unsigned)(v >> 32);
        vote = votes != seen[k & 1];
        seen[k & 1] = votes;
    }
    __syncthreads();
    return vote != 0;
}

// `steps` steps of dem_step_fused_l2/_l4 (SILO_CUDA_LANES threads a grain) in one cooperative
// launch (SILO_CUDA_PERSIST), one grid barrier (grid_barrier_count) a step in place of a kernel
// boundary: for small systems, whose step is a few round trips to memory plus a launch. Step j
// is what the fused kernel's launch j would do, with its loads hoisted (SILO_CUDA_HOIST's order:
// the list, the grain's own row and state, then the partner rows): the rebuild the step before
// flagged (grid (rot + j) % 3, passed as cc0/ci0/f0 with rot already applied by the host), the
// step, binning into grid j + 1 and clearing grid j + 2; the predictor rows alternate between
// pred_a (read at even j) and pred_b. What other blocks write in this launch (predictor rows,
// cell grids, flags) is read through L2 only (ld.global.cg); the grain's own list, history and
// state are written only by its own group, in its own block, so plain loads see them. The same
// device functions in the same order as the fused kernels: the same bits. Contact forces are
// recorded at the last step when `record`. Every thread of the grid reaches every barrier
// (threads beyond the system's grains, and silos no longer active, step nothing).
//
// CARRY (dem_steps_persist_*; SILO_CUDA_PERSIST_CARRY=1, the default): what a step reads of its
// own grain — its list (length, ids, ζ, the walls' ζ), its predictor row, velocity,
// acceleration, θ, reference position — is what its own group wrote at the step before, so it is
// kept in registers from step to step (FinishHeld::keep, lanes_forces_hoisted's ζ, the row passed
// from the group's first lane by shuffles) instead of loaded again: after the first step a step
// loads only its rebuild flag and its partners' rows (and, after a rebuild, the new list). The
// same values: the same bits. Without it (dem_steps_reload_*) every step loads them as the fused
// kernel does.
//
// LAZY (with CARRY; dem_steps_persist_*, SILO_CUDA_PERSIST_BIN=due, the default): the centres
// are binned only when a rebuild is due and at the launch's last step, instead of at every
// step — the binning's atomic is a round trip to L2 in every step's chain. A step whose rebuild
// flag is set (the same value in every thread: written before the last barrier, cleared only
// after the next) first bins the centres it starts from into grid j % 3 (clear: cleared at step
// j − 2 and not binned into since; grid 1 is clear at the launch's start), then passes one more
// grid barrier, then rebuilds from it as the fused kernel would from its own binning. The last step bins into
// grid j + 1 as the fused kernel does, so the launch leaves the grids as `steps` fused launches
// leave them. The lists are built from a cell's grains in ascending order whatever order the
// atomics put them in: the same bits. (dem_steps_persist_every_* bins at every step.)
//
// A full cell (more than CELL_CAP grains): which grains the atomics leave out of it depends on
// their order, so bin_grain's report (the lowest grain left out) could name another grain in a
// silo stepped alone than in an ensemble, and a report at the launch's last step would depend
// on where launches end. So the lazy kernel bins quietly (bin_quiet) and reports at each
// rebuild instead: every grain whose own cell in the grid it rebuilds from holds more than
// CELL_CAP reports itself, labelled with the step whose centres were binned — the lowest grain
// of any full cell, at the first rebuild that meets one, whatever the order and the batches.
//
// VOTE (with LAZY; SILO_CUDA_PERSIST_SYNC=vote, the default): after the first step the rebuild
// flag is not loaded but comes with the barrier (grid_barrier_vote: any grain that set it in
// the step before voted); the flag words are still written and cleared as before, so that the
// launch leaves them as the fused launches would. DEFER (with CARRY; SILO_CUDA_PERSIST_DEFER=1,
// the default): each grain's velocity, acceleration and θ, read by no one else and carried,
// are written at the launch's last step only. Neither changes a value: the same bits.
template <int LANES, bool CARRY, bool LAZY, bool VOTE = false, bool DEFER = false>
__device__ __forceinline__ void steps_persist_lanes(int n, int steps, const Silo* silos, const int* silo_of,
                                                    const long long* counter, double dt, double* pred_a,
                                                    double* pred_b, double* vel, double* acc, double* theta,
                                                    const double* inv_mass, const double* inv_inertia,
                                                    double* ref_pos, unsigned* ids, unsigned* len, double* zeta,
                                                    double* wall_zeta, int* cc0, int* ci0, int* f0, int* cc1,
                                                    int* ci1, int* f1, int* cc2, int* ci2, int* f2,
                                                    int total_cells, unsigned* bar, ErrorWord* errors, int record,
                                                    double* slot_force, double* wall_force) {
    const int t = blockIdx.x * blockDim.x + threadIdx.x;
    const int threads = gridDim.x * blockDim.x;
    const int i = t / LANES, lane = t % LANES;
    int* cc[3] = {cc0, cc1, cc2};
    int* ci[3] = {ci0, ci1, ci2};
    int* fl[3] = {f0, f1, f2};
    bool on = false;
    Silo s;
    if (i < n) {
        s = silos[silo_of[i]];
        on = s.active != 0;
    }
    const unsigned gmask = group_mask<LANES>();
    const long long c0 = *counter;
    static_assert(CARRY || !LAZY, "lazy binning bins the carried centres");
    static_assert(LAZY || !VOTE, "the vote is the lazy kernel's");
    static_assert(CARRY || !DEFER, "deferred stores are of carried state");
    Row me;
    GroupList<LANES> gl;
    FinishHeld h;
    unsigned barriers = 0;
    unsigned seen[2] = {0u, 0u};
    bool voted = false;  // VOTE: the rebuild flag the last barrier carried
    for (int j = 0; j < steps; ++j) {
        const double* pin = (j & 1) ? pred_b : pred_a;
        double* pout = (j & 1) ? pred_a : pred_b;
        const int g = j % 3, gn = (j + 1) % 3, gc = (j + 2) % 3;
        for (int c = t; c < total_cells; c += threads) cc[gc][c] = 0;
        if (t == 0) *fl[gc] = 0;
        int rebuild;
        if (VOTE && j > 0)
            rebuild = voted ? 1 : 0;
        else
            rebuild = (on || LAZY) ? ldi<true>(fl[g]) : 0;
        if (LAZY && j > 0 && rebuild != 0) {
            if (on && lane == 0 && isfinite(me.x) && isfinite(me.z)) bin_quiet(s, i, me.x, me.z, cc[g], ci[g]);
            if (VOTE)
                grid_barrier_vote(bar, ++barriers, false, seen);
            else
                grid_barrier_count(bar, ++barriers);
        }
        bool flagged = false;
        if (on) {
            if (!CARRY || j == 0) {
                me = ldrow<true>(pin + 6 * (size_t)i);
                load_group_list<LANES>(n, i, lane, ids, len, zeta, wall_zeta, gl);
                load_partners<LANES, true>(lane, pin, gl);
                if (lane == 0) h.load(i, me, vel, acc, theta, inv_mass, inv_inertia, ref_pos);
            } else {
                load_partners<LANES, true>(lane, pin, gl);
            }
            const long long step = c0 + j + 1;
            if (rebuild != 0) {
                if (lane == 0 && LAZY && isfinite(me.x) && isfinite(me.z)) {
                    int cx, cz;
                    if (ldi<true>(cc[g] + cell_of(s, me.x, me.z, &cx, &cz)) > CELL_CAP)
                        report_error(errors, s, ERR_CELL, step - 1, i);
                }
                if (lane == 0)
                    build_grain<true>(s, n, i, step - 1, dt, pin, cc[g], ci[g], ids, len, zeta, ref_pos, errors);
                __syncwarp(gmask);
                load_group_list<LANES>(n, i, lane, ids, len, zeta, wall_zeta, gl);
                load_partners<LANES, true>(lane, pin, gl);
                if (lane == 0) { h.ref_[0] = ref_pos[2 * i]; h.ref_[1] = ref_pos[2 * i + 1]; }
            }
            const double base_z = base_height(s, step, dt);
            double f[3];
            lanes_forces_hoisted<LANES>(s, n, i, lane, gmask, me, gl, zeta, wall_zeta, base_z, dt,
                                        record != 0 && j == steps - 1, slot_force, wall_force, f);
            if (lane == 0)
                flagged = finish_core(s, i, step, dt, f, h, pout, vel, acc, theta, cc[gn], ci[gn], fl[gn], errors,
                                      !LAZY, !DEFER || j == steps - 1);
            if (LAZY && j == steps - 1 && lane == 0 && isfinite(h.next.x) && isfinite(h.next.z))
                bin_quiet(s, i, h.next.x, h.next.z, cc[gn], ci[gn]);
            if (CARRY) {
                // The row the first lane wrote to pout: the next step's own row of every lane.
                me.x = __shfl_sync(gmask, h.next.x, 0, LANES);
                me.z = __shfl_sync(gmask, h.next.z, 0, LANES);
                me.vx = __shfl_sync(gmask, h.next.vx, 0, LANES);
                me.vz = __shfl_sync(gmask, h.next.vz, 0, LANES);
                me.w = __shfl_sync(gmask, h.next.w, 0, LANES);
                me.r = __shfl_sync(gmask, h.next.r, 0, LANES);
            }
        }
        if (VOTE)
            voted = grid_barrier_vote(bar, ++barriers, flagged, seen);
        else
            grid_barrier_count(bar, ++barriers);
    }
}

#define DEM_STEPS_PERSIST(NAME, LANES, CARRY, LAZY, VOTE, DEFER)                                                    \
    extern "C" __global__ void NAME(                                                                                \
        int n, int steps, const Silo* silos, const int* silo_of, const long long* counter, double dt,               \
        double* pred_a, double* pred_b, double* vel, double* acc, double* theta, const double* inv_mass,            \
        const double* inv_inertia, double* ref_pos, unsigned* ids, unsigned* len, double* zeta,                     \
        double* wall_zeta, int* cc0, int* ci0, int* f0, int* cc1, int* ci1, int* f1, int* cc2, int* ci2,            \
        int* f2, int total_cells, unsigned* bar, ErrorWord* errors, int record, double* slot_force,                 \
        double* wall_force) {                                                                                       \
        steps_persist_lanes<LANES, CARRY, LAZY, VOTE, DEFER>(                                                       \
            n, steps, silos, silo_of, counter, dt, pred_a, pred_b, vel, acc, theta, inv_mass, inv_inertia, ref_pos, \
            ids, len, zeta, wall_zeta, cc0, ci0, f0, cc1, ci1, f1, cc2, ci2, f2, total_cells, bar, errors, record,  \
            slot_force, wall_force);                                                                                \
    }

// dem_steps_persist_*: carry, bin when due, the flag by vote, own state written at the end (the
// defaults); _flag_: the flag loaded, own state written every step; _vote_ and _defer_ one of
// the two each (SILO_CUDA_PERSIST_SYNC, SILO_CUDA_PERSIST_DEFER: for A/B); _every_: carry,
// binning every step; _reload_: nothing carried. With 8 threads a grain (SILO_CUDA_LANES=8) only
// the default form.
DEM_STEPS_PERSIST(dem_steps_persist_l2, 2, true, true, true, true)
DEM_STEPS_PERSIST(dem_steps_persist_l4, 4, true, true, true, true)
DEM_STEPS_PERSIST(dem_steps_persist_l8, 8, true, true, true, true)
DEM_STEPS_PERSIST(dem_steps_persist_flag_l2, 2, true, true, false, false)
DEM_STEPS_PERSIST(dem_steps_persist_flag_l4, 4, true, true, false, false)
DEM_STEPS_PERSIST(dem_steps_persist_vote_l2, 2, true, true, true, false)
DEM_STEPS_PERSIST(dem_steps_persist_vote_l4, 4, true, true, true, false)
DEM_STEPS_PERSIST(dem_steps_persist_defer_l2, 2, true, true, false, true)
DEM_STEPS_PERSIST(dem_steps_persist_defer_l4, 4, true, true, false, true)
DEM_STEPS_PERSIST(dem_steps_persist_every_l2, 2, true, false, false, false)
DEM_STEPS_PERSIST(dem_steps_persist_every_l4, 4, true, false, false, false)
DEM_STEPS_PERSIST(dem_steps_reload_l2, 2, false, false, false, false)
DEM_STEPS_PERSIST(dem_steps_reload_l4, 4, false, false, false, false)

// Adds `add` to the step counter (the last node of a captured batch).
extern "C" __global__ void dem_counter(long long* counter, long long add) {
    if (blockIdx.x == 0 && threadIdx.x == 0) *counter += add;
}

// Packs the current state (centres and radii of `cur`, velocities) of grains g0 .. g0+m (one
// silo) into pred layout, for a record-only evaluation.
extern "C" __global__ void dem_pack(int g0, int m, const double* cur, const double* vel, double* out) {
    int i = g0 + blockIdx.x * blockDim.x + threadIdx.x;
    if (i >= g0 + m) return;
    double* o = out + 6 * (size_t)i;
    o[0] = cur[6 * (size_t)i];
    o[1] = cur[6 * (size_t)i + 1];
    o[2] = vel[3 * i];
    o[3] = vel[3 * i + 1];
    o[4] = vel[3 * i + 2];
    o[5] = cur[6 * (size_t)i + 5];
}

// Records the contact forces of `state` (packed current state) of grains g0 .. g0+m (one silo)
// without changing anything (mirrors silo_dem::cpu::CpuBackend::record_pass).
extern "C" __global__ void dem_record(int n, int g0, int m, const Silo* silos, const int* silo_of,
                                      const long long* counter, double dt, const double* state,
                                      const unsigned* ids, const unsigned* len, double* zeta, double* wall_zeta,
                                      double* slot_force, double* wall_force) {
    int i = g0 + blockIdx.x * blockDim.x + threadIdx.x;
    if (i >= g0 + m) return;
    const Silo s = silos[silo_of[i]];
    double base_z = base_height(s, *counter, dt);
    double f[3];
    grain_forces<false>(s, n, i, state, ids, len, zeta, wall_zeta, base_z, 0.0, false, true, slot_force,
                        wall_force, f);
}

// Per-silo sums in a fixed order (one block per silo, 256 threads): wall forces as in
// silo_dem::measure::WallForces, kinetic energy, and the top of the column max(z + R).
// out[8*s + ...] = left_n, left_t, right_n, right_t, base_n, base_t, ke, top.
extern "C" __global__ void dem_reduce(int nsilo, const Silo* silos, int n, const double* wall_force,
                                      const double* cur, const double* vel, const double* mass,
                                      const double* inertia, double* out) {
    __shared__ double sh[8][256];
    int s = blockIdx.x;
    if (s >= nsilo) return;
    const Silo si = silos[s];
    int t = threadIdx.x;
    double acc[8] = {0, 0, 0, 0, 0, 0, 0, -1e300};
    for (int g = si.grain0 + t; g < si.grain0 + si.count; g += 256) {
        acc[0] += wall_force[2 * ((size_t)0 * n + g)];
        acc[1] += -wall_force[2 * ((size_t)0 * n + g) + 1];
        acc[2] += wall_force[2 * ((size_t)1 * n + g)];
        acc[3] += wall_force[2 * ((size_t)1 * n + g) + 1];
        acc[4] += wall_force[2 * ((size_t)2 * n + g)];
        acc[5] += wall_force[2 * ((size_t)2 * n + g) + 1];
        double vx = vel[3 * g], vz = vel[3 * g + 1], w = vel[3 * g + 2];
        acc[6] += 0.5 * mass[g] * (vx * vx + vz * vz) + 0.5 * inertia[g] * w * w;
        double top = cur[6 * (size_t)g + 1] + cur[6 * (size_t)g + 5];
        acc[7] = top > acc[7] ? top : acc[7];
    }
    for (int k = 0; k < 8; ++k) sh[k][t] = acc[k];
    __syncthreads();
    for (int half = 128; half > 0; half >>= 1) {
        if (t < half) {
            for (int k = 0; k < 7; ++k) sh[k][t] += sh[k][t + half];
            sh[7][t] = sh[7][t + half] > sh[7][t] ? sh[7][t + half] : sh[7][t];
        }
        __syncthreads();
    }
    if (t < 8) out[8 * s + t] = sh[t][0];
}
