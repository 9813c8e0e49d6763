// silo-cuda measurement kernels: the contact-resolved measurements of silo_dem::measure,
// computed on the GPU from the recorded contact forces of one silo (grains g0 .. g0+m of the
// ensemble arrays), in the CPU's summation order wherever the CPU sums sequentially:
//
//   obs_stress      σ_ij per cell (StressField::compute): one block per row of cells gathers,
//                   in ascending grain order, the grains whose contacts can reach the row, and
//                   each thread sums its own cells — the CPU's order, so the sums are bitwise
//                   the CPU's.
//   obs_walls       the wall contacts (wall_contacts), compacted in (grain, wall) order.
//   obs_profile     the wall profile (WallProfile::compute) from that list, per height bin.
//   obs_psi6_grain  per-grain e^{6iθ} sums (Psi6::compute), then obs_psi6_sum: a fixed-order
//                   tree sum (deterministic; rounding differs from the CPU's sequential sum).
//
// Contacts are those of ContactFrame::contacts: a pair once, owned by the lower index, when
// the owner's recorded force is not (0, 0); a wall when its (f_n, f_s) is not (0, 0).
// Same layouts as dem.cu (cur: packed current state, 6 per grain: x, z, ., ., ., R).

// Ordered compaction within a block: threads with `keep` write `value` to list[] in thread
// order. All threads must call it. Returns the number kept. `warp_n` is shared scratch [32].
__device__ int block_compact(bool keep, int value, int* list, int* warp_n) {
    unsigned lane = threadIdx.x & 31, warp = threadIdx.x >> 5;
    unsigned ballot = __ballot_sync(0xffffffffu, keep);
    if (lane == 0) warp_n[warp] = __popc(ballot);
    __syncthreads();
    int offset = 0, total = 0;
    int warps = (blockDim.x + 31) >> 5;
    for (int w = 0; w < warps; ++w) {
        if (w < (int)warp) offset += warp_n[w];
        total += warp_n[w];
    }
    if (keep) list[offset + __popc(ballot & ((1u << lane) - 1u))] = value;
    __syncthreads();
    return total;
}

// mirrors the cell_of closure of silo_dem::measure::StressField::compute (−1 for none)
__device__ __forceinline__ int stress_cell(double x, double z, double width, double base_z, double h,
                                           int nc, int rows) {
    double cx = floor(x / h), cz = floor((z - base_z) / h);
    if (x == width) cx = (double)nc - 1.0;
    if (z - base_z == (double)rows * h) cz = (double)rows - 1.0;
    if (cx < 0.0 || cz < 0.0 || cx >= (double)nc || cz >= (double)rows) return -1;
    return (int)cz * nc + (int)cx;
}

// MAX_CUTS: passed by kernels.rs (-DMAX_CUTS), see dem.cu.

// Adds s · F ⊗ b to one cell (the `add` closure of StressField::compute).
__device__ __forceinline__ void add_dyad(double* out, int cells, int cell, double s, double f0, double f1,
                                         double b0, double b1) {
    out[cell] += s * f0 * b0;
    out[cells + cell] += s * f0 * b1;
    out[2 * cells + cell] += s * f1 * b0;
    out[3 * cells + cell] += s * f1 * b1;
}

// Adds one contact's dyad to `cell` (mirrors the `add` closure and split_branch of
// StressField::compute). out: 4 arrays of cells (sxx, sxz, szx, szz) of stride `cells`.
__device__ void stress_add(double* out, int cells, int cell, double width, double base_z, double h, int nc,
                           int rows, int branch_rule, double cx0, double cz0, double px, double pz, double f0,
                           double f1, double b0, double b1) {
    double area = h * h;
    if (!branch_rule) {
        if (stress_cell(px, pz, width, base_z, h, nc, rows) == cell)
            add_dyad(out, cells, cell, 1.0 / area, f0, f1, b0, b1);
        return;
    }
    // mirrors silo_dem::measure::split_branch
    double cuts[MAX_CUTS];
    int nct = 0;
    cuts[nct++] = 0.0;
    cuts[nct++] = 1.0;
    double centre[2] = {cx0, cz0}, b[2] = {b0, b1}, origin[2] = {0.0, base_z};
    for (int axis = 0; axis < 2; ++axis) {
        double p0 = centre[axis] - origin[axis], d = -b[axis];
        if (d == 0.0) continue;
        double lo = d > 0.0 ? p0 : p0 + d, hi = d > 0.0 ? p0 + d : p0;
        double k = floor(lo / h) + 1.0;
        while (k * h < hi) {
            double t = (k * h - p0) / d;
            if (t > 0.0 && t < 1.0 && nct < MAX_CUTS) cuts[nct++] = t;
            k += 1.0;
        }
    }
    for (int a = 1; a < nct; ++a) {  // insertion sort: the same sorted values as the CPU's
        double v = cuts[a];
        int c = a - 1;
        while (c >= 0 && cuts[c] > v) { cuts[c + 1] = cuts[c]; --c; }
        cuts[c + 1] = v;
    }
    for (int a = 0; a + 1 < nct; ++a) {
        double t0 = cuts[a], t1 = cuts[a + 1];
        if (t1 > t0) {
            double tm = 0.5 * (t0 + t1);
            if (stress_cell(centre[0] - tm * b[0], centre[1] - tm * b[1], width, base_z, h, nc, rows) == cell)
                add_dyad(out, cells, cell, (t1 - t0) / area, f0, f1, b0, b1);
        }
    }
}

// One block per row of cells (blockIdx.x = row), any block size that is a multiple of 32.
// `reach` bounds how far a contact's segment extends from its owner's centre (2 R_max).
// `out` must be zeroed: 4 × nc × rows doubles.
extern "C" __global__ void obs_stress(int g0, int m, int n, const double* cur, const unsigned* ids,
                                      const unsigned* len, const double* slot_force, const double* wall_force,
                                      double width, double base_z, double h, int nc, int rows, int branch_rule,
                                      double reach, double* out) {
    __shared__ int list[1024];
    __shared__ int warp_n[32];
    int row = blockIdx.x;
    int cells = nc * rows;
    double lo = base_z + (double)row * h - reach - 1e-6 * h;
    double hi = base_z + (double)(row + 1) * h + reach + 1e-6 * h;
    for (int start = 0; start < m; start += blockDim.x) {
        int li = start + threadIdx.x;
        bool keep = false;
        if (li < m) {
            double z = cur[6 * (size_t)(g0 + li) + 1];
            keep = z >= lo && z <= hi;
        }
        int count = block_compact(keep, g0 + li, list, warp_n);
        for (int cx = threadIdx.x; cx < nc; cx += blockDim.x) {
            int cell = row * nc + cx;
            for (int e = 0; e < count; ++e) {
                int i = list[e];
                const double* p = cur + 6 * (size_t)i;
                double px = p[0], pz = p[1], ri = p[5];
                unsigned l = len[i];
                for (unsigned k = 0; k < l; ++k) {
                    size_t slot = (size_t)k * n + i;
                    unsigned j = ids[slot];
                    double f0 = slot_force[2 * slot], f1 = slot_force[2 * slot + 1];
                    if ((int)j < i || (f0 == 0.0 && f1 == 0.0)) continue;
                    const double* q = cur + 6 * (size_t)j;
                    // mirrors ContactFrame::contacts (pair record)
                    double b0 = px - q[0], b1 = pz - q[1];
                    double d = sqrt(b0 * b0 + b1 * b1);
                    double xi = ri + q[5] - d;
                    double rch = ri - 0.5 * xi;
                    stress_add(out, cells, cell, width, base_z, h, nc, rows, branch_rule, px, pz,
                               px - b0 / d * rch, pz - b1 / d * rch, f0, f1, b0, b1);
                }
                for (int w = 0; w < 3; ++w) {
                    size_t slot = (size_t)w * n + i;
                    double fn = wall_force[2 * slot], fs = wall_force[2 * slot + 1];
                    if (fn == 0.0 && fs == 0.0) continue;
                    // mirrors ContactFrame::contacts (wall record) and contact::wall_force_vector
                    double qx = w == 0 ? 0.0 : (w == 1 ? width : px);
                    double qz = w == 2 ? base_z : pz;
                    double f0 = w == 0 ? fn : (w == 1 ? -fn : fs);
                    double f1 = w == 0 ? -fs : (w == 1 ? fs : fn);
                    double b0 = 2.0 * (px - qx), b1 = 2.0 * (pz - qz);
                    stress_add(out, cells, cell, width, base_z, h, nc, rows, branch_rule, px, pz, qx, qz, f0,
                               f1, b0, b1);
                }
            }
        }
        __syncthreads();  // the list is rewritten by the next chunk
    }
}

// The wall contacts of one silo in (grain, wall) order (mirrors measure::wall_contacts).
// One block. Writes wall, position, normal, tangential for each (capacity 3m) and the count.
extern "C" __global__ void obs_walls(int g0, int m, int n, const double* cur, const double* wall_force,
                                     double base_z, int* wc_wall, double* wc_pos, double* wc_normal,
                                     double* wc_tangential, int* wc_count) {
    __shared__ int list[1024];
    __shared__ int warp_n[32];
    int total = 0;
    int entries = 3 * m;
    for (int start = 0; start < entries; start += blockDim.x) {
        int e = start + threadIdx.x;
        bool keep = false;
        if (e < entries) {
            int i = g0 + e / 3, w = e % 3;
            size_t slot = (size_t)w * n + i;
            keep = !(wall_force[2 * slot] == 0.0 && wall_force[2 * slot + 1] == 0.0);
        }
        int count = block_compact(keep, e, list, warp_n);
        for (int k = threadIdx.x; k < count; k += blockDim.x) {
            int ee = list[k];
            int i = g0 + ee / 3, w = ee % 3;
            size_t slot = (size_t)w * n + i;
            double fn = wall_force[2 * slot], fs = wall_force[2 * slot + 1];
            const double* p = cur + 6 * (size_t)i;
            int at = total + k;
            wc_wall[at] = w;
            if (w == 2) {
                wc_pos[at] = p[0];
                wc_normal[at] = fn;
                wc_tangential[at] = fs;
            } else {
                wc_pos[at] = p[1] - base_z;
                wc_normal[at] = fn;  // left: F_x = f_n; right: −F_x = f_n
                wc_tangential[at] = w == 0 ? -fs : fs;
            }
        }
        total += count;
        __syncthreads();
    }
    if (threadIdx.x == 0) *wc_count = total;
}

// Wall profile (mirrors WallProfile::compute) from obs_walls' list: one thread per bin sums the
// side-wall contacts of its bin in list order. out: 4 arrays of nb (left n, left t, right n,
// right t), written whole.
extern "C" __global__ void obs_profile(const int* wc_count, const int* wc_wall, const double* wc_pos,
                                       const double* wc_normal, const double* wc_tangential, double bin, int nb,
                                       double* out) {
    int k = blockIdx.x * blockDim.x + threadIdx.x;
    if (k >= nb) return;
    double ln = 0.0, lt = 0.0, rn = 0.0, rt = 0.0;
    int count = *wc_count;
    for (int e = 0; e < count; ++e) {
        int w = wc_wall[e];
        if (w == 2) continue;
        double kk = floor(wc_pos[e] / bin);
        if (!(kk >= 0.0 && kk < (double)nb) || (int)kk != k) continue;
        if (w == 0) {
            ln += wc_normal[e] / bin;
            lt += wc_tangential[e] / bin;
        } else {
            rn += wc_normal[e] / bin;
            rt += wc_tangential[e] / bin;
        }
    }
    out[k] = ln;
    out[nb + k] = lt;
    out[2 * nb + k] = rn;
    out[3 * nb + k] = rt;
}

// Per-grain parts of ψ6 (mirrors Psi6::compute): part[5*li ..] = (Σcos, Σsin, count) over the
// pairs the grain owns, then |Σ e^{6iθ}|/k over all its pairs and 1 when k ≥ 2 (else 0, 0).
// θ is the direction of the owner's branch vector, as on the CPU.
extern "C" __global__ void obs_psi6_grain(int g0, int m, int n, const double* cur, const unsigned* ids,
                                          const unsigned* len, const double* slot_force, double* part) {
    int li = blockIdx.x * blockDim.x + threadIdx.x;
    if (li >= m) return;
    int i = g0 + li;
    const double* p = cur + 6 * (size_t)i;
    double own_c = 0.0, own_s = 0.0, own_k = 0.0, all_c = 0.0, all_s = 0.0;
    int all_k = 0;
    unsigned l = len[i];
    for (unsigned k = 0; k < l; ++k) {
        size_t slot = (size_t)k * n + i;
        int j = (int)ids[slot];
        const double* q = cur + 6 * (size_t)j;
        double f0, f1, b0, b1;
        if (j > i) {
            f0 = slot_force[2 * slot];
            f1 = slot_force[2 * slot + 1];
            b0 = p[0] - q[0];
            b1 = p[1] - q[1];
        } else {
            // the owner j's record of this pair
            f0 = 0.0;
            f1 = 0.0;
            unsigned lj = len[j];
            for (unsigned kj = 0; kj < lj; ++kj) {
                size_t sj = (size_t)kj * n + j;
                if ((int)ids[sj] == i) { f0 = slot_force[2 * sj]; f1 = slot_force[2 * sj + 1]; break; }
            }
            b0 = q[0] - p[0];
            b1 = q[1] - p[1];
        }
        if (f0 == 0.0 && f1 == 0.0) continue;
        double th = 6.0 * atan2(b1, b0);
        double s, c;
        sincos(th, &s, &c);
        if (j > i) { own_c += c; own_s += s; own_k += 1.0; }
        all_c += c;
        all_s += s;
        all_k += 1;
    }
    double* o = part + 5 * (size_t)li;
    o[0] = own_c;
    o[1] = own_s;
    o[2] = own_k;
    o[3] = all_k >= 2 ? hypot(all_c, all_s) / (double)all_k : 0.0;
    o[4] = all_k >= 2 ? 1.0 : 0.0;
}

// Sums obs_psi6_grain's parts over m grains in a fixed order (one block of 256 threads):
// out[0..5] = Σ own cos, Σ own sin, pair count, Σ local ψ6, grains with ≥ 2 contacts.
extern "C" __global__ void obs_psi6_sum(int m, const double* part, double* out) {
    __shared__ double sh[5][256];
    int t = threadIdx.x;
    double acc[5] = {0, 0, 0, 0, 0};
    for (int g = t; g < m; g += 256)
        for (int c = 0; c < 5; ++c) acc[c] += part[5 * (size_t)g + c];
    for (int c = 0; c < 5; ++c) sh[c][t] = acc[c];
    __syncthreads();
    for (int half = 128; half > 0; half >>= 1) {
        if (t < half)
            for (int c = 0; c < 5; ++c) sh[c][t] += sh[c][t + half];
        __syncthreads();
    }
    if (t < 5) out[t] = sh[t][0];
}
