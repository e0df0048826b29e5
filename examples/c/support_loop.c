/*
 * A support loop in C: the inverted pendulum of examples/pendulum.json (ZOH at 20 ms), an
 * operator pushing with a constant force the controller does not know, an unknown offset in
 * the measured angle, and the washout controller of `washout design` loaded from its file.
 * Support fades in bumplessly, the loop settles with u -> 0 (K(1) = 0: no bias for the
 * operator to fight), then support fades out to exactly 0.
 *
 *   cargo build --release -p washout-ffi
 *   washout design examples/pendulum.json --state-poles=0.9,0.85 --observer-poles=0.8,0.75 -o k.json
 *   cc -O2 -I crates/ffi/include examples/c/support_loop.c target/release/libwashout_ffi.a -lm -lpthread -ldl -o support_loop
 *   ./support_loop k.json
 *
 * Exit status 0 when every check holds.
 */
#include <math.h>
#include <stdio.h>
#include <time.h>
#include "washout.h"

static const double A[2][2] = {{1.003422866060608, 0.02002281390419343},
                               {0.3424817393847223, 1.003422866060608}};
static const double B[2] = {-0.0011796522886694828, -0.11803247937225296};

static int check(int ok, const char *what) {
  printf("%s: %s\n", ok ? "ok  " : "FAIL", what);
  return ok ? 0 : 1;
}

int main(int argc, char **argv) {
  if (argc != 2) {
    fprintf(stderr, "usage: %s CONTROLLER.json\n", argv[0]);
    return 2;
  }
  char err[256];
  washout_controller *k = washout_controller_load(argv[1], err, sizeof err);
  if (!k) {
    fprintf(stderr, "error: %s\n", err);
    return 2;
  }
  if (washout_controller_inputs(k) != 1 || washout_controller_outputs(k) != 1) {
    fprintf(stderr, "error: expected a SISO controller\n");
    return 2;
  }
  const double v = 0.05;      /* the operator's constant force (N), unknown to the controller */
  const double offset = 0.1;  /* an unknown offset of the measured angle (rad) */
  double x[2] = {0.0, 0.0}, y, u = NAN, first = NAN, gain_mid = NAN;
  int failures = 0;
  washout_controller_set_fade(k, 0.5);
  washout_controller_set_support(k, 1);
  for (int step = 0; step < 3000; step++) {
    y = x[0] + offset;
    if (washout_controller_step(k, &y, &u) != 0) return check(0, "step");
    if (step == 0) first = u;
    if (step == 10) gain_mid = washout_controller_gain(k);
    double x0 = A[0][0] * x[0] + A[0][1] * x[1] + B[0] * (u + v);
    double x1 = A[1][0] * x[0] + A[1][1] * x[1] + B[1] * (u + v);
    x[0] = x0;
    x[1] = x1;
  }
  printf("after 60 s: theta = %.6f rad, u = %.3e N, gain %.2f\n", x[0], u, washout_controller_gain(k));
  failures += check(fabs(first) < 1e-12, "bumpless start: the first u is K(1) y = 0");
  failures += check(gain_mid > 0.0 && gain_mid < 1.0, "the support fades in over 0.5 s");
  failures += check(fabs(u) < 1e-9, "u -> 0 at steady state with the offset and the constant force");
  failures += check(isfinite(x[0]) && fabs(x[0]) < 1.0, "the loop is stable");
  washout_controller_set_support(k, 0);
  for (int step = 0; step < 26; step++) {
    y = x[0] + offset;
    washout_controller_step(k, &y, &u);
    double x0 = A[0][0] * x[0] + A[0][1] * x[1] + B[0] * (u + v);
    double x1 = A[1][0] * x[0] + A[1][1] * x[1] + B[1] * (u + v);
    x[0] = x0;
    x[1] = x1;
  }
  failures += check(u == 0.0 && washout_controller_gain(k) == 0.0, "faded out: u is exactly 0 after 0.5 s");
  y = NAN;
  washout_controller_set_support(k, 1);
  failures += check(washout_controller_step(k, &y, &u) == 1 && u == 0.0, "a NaN measurement gives status 1 and u = 0");
  /* The cost of one step, for the record (criterion gives the benchmark figure). */
  struct timespec t0, t1;
  const int n = 1000000;
  y = 0.01;
  clock_gettime(CLOCK_MONOTONIC, &t0);
  for (int i = 0; i < n; i++) washout_controller_step(k, &y, &u);
  clock_gettime(CLOCK_MONOTONIC, &t1);
  printf("step: %.1f ns per call (%d calls)\n",
         ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / n, n);
  washout_controller_free(k);
  return failures ? 1 : 0;
}
