// Per-function parity (silo_cuda::parity): the contact law and the integrator of dem.cu
// evaluated on a table of inputs, to be compared bitwise with silo-dem's Rust functions, so a
// drift between dem.cu and contact.rs / integrator.rs is caught at the function, not after
// 30 000 steps. One thread per case; PARITY_IN inputs and PARITY_OUT outputs a case (the
// layout is silo_cuda::parity's).
#define PARITY_IN 17
#define PARITY_OUT 24

extern "C" __global__ void parity_contact(int n, const double* in, double* out) {
    int c = blockIdx.x * blockDim.x + threadIdx.x;
    if (c >= n) return;
    const double* x = in + (size_t)c * PARITY_IN;
    double* o = out + (size_t)c * PARITY_OUT;
    for (int k = 0; k < PARITY_OUT; ++k) o[k] = 0.0;
    Silo s = {};
    s.k_n = x[0];
    s.k_s = x[1];
    s.gamma_n = x[2];
    s.gamma_s = x[3];
    s.mu = x[4];
    s.mu_w = x[4];
    s.cap = (int)x[16];
    double dt = x[5], dx = x[6], dz = x[7], dvx = x[8], dvz = x[9];
    double w_a = x[10], w_b = x[11], r_a = x[12], r_b = x[13], zeta0 = x[14], f_n_in = x[15];
    // normal_force(xi = dx, xi_dot = dvx)
    o[0] = normal_force(s.k_n, s.gamma_n, dx, dvx);
    // tangential_force(f_n = f_n_in, v_s = dvz, ζ = zeta0)
    double z = zeta0;
    o[1] = tangential_force(s.k_s, s.gamma_s, s.mu, s.cap, f_n_in, dvz, &z, dt);
    o[2] = z;
    // grain_contact
    z = zeta0;
    double f_n = 0.0, f_s = 0.0, nx = 0.0, nz = 0.0;
    bool hit = grain_contact(s, dt, dx, dz, dvx, dvz, w_a, w_b, r_a, r_b, &z, &f_n, &f_s, &nx, &nz);
    o[3] = hit ? 1.0 : 0.0;
    o[4] = f_n;
    o[5] = f_s;
    o[6] = nx;
    o[7] = nz;
    o[8] = z;
    // wall_contact(gap = dx, vn = dvx, vt = dvz, w = w_a, r = r_a)
    z = zeta0;
    f_n = 0.0;
    f_s = 0.0;
    hit = wall_contact(s, dt, dx, dvx, dvz, w_a, r_a, &z, &f_n, &f_s);
    o[9] = hit ? 1.0 : 0.0;
    o[10] = f_n;
    o[11] = f_s;
    o[12] = z;
    // predictor: position (dx, dz), v = (dvx, dvz, w_a), a = (w_b, f_n_in, zeta0), radius r_a
    double v[3] = {dvx, dvz, w_a};
    double a[3] = {w_b, f_n_in, zeta0};
    o[13] = predict_r(dx, v[0], a[0], dt);
    o[14] = predict_r(dz, v[1], a[1], dt);
    o[15] = predict_v(v[0], a[0], dt);
    o[16] = predict_v(v[1], a[1], dt);
    o[17] = predict_v(v[2], a[2], dt);
    o[18] = r_a;
    // corrector with a_new = (dx, dz, r_b)
    double a_new[3] = {dx, dz, r_b};
    for (int d = 0; d < 3; ++d) o[19 + d] = correct_v(v[d], a[d], a_new[d], dt);
}
