/* Drives one instrument of a Fissure package live and prints the forces.
 *
 *   drive_spatula PACKAGE.fsp [STEPS] [OFFSET_MM] [INSTRUMENT]
 *
 * Each step the instrument is set (fissure_set_instrument_pose) to the package's own scripted
 * pose at the end of the step, pushed OFFSET_MM (default 0) further along the blade's thickness
 * axis: what a training app does with a haptic device's pose. With offset 0 the forces equal
 * those of `fissure run PACKAGE.fsp`. One line per step and instrument:
 *   step,time_s,instrument,fx_n,fy_n,fz_n,contact_nodes,removed_total
 * Build: cc drive_spatula.c -I capi/include -L target/release -lfissure_capi
 *        -Wl,-rpath,$PWD/target/release -o drive_spatula */
#include <stdio.h>
#include <stdlib.h>

#include "fissure.h"

static int check(FissureStatus s, const char *what) {
  if (s != FISSURE_OK) {
    fprintf(stderr, "%s failed (%d): %s\n", what, (int)s, fissure_last_error());
    return 0;
  }
  return 1;
}

/* v rotated by the unit quaternion q = (w, x, y, z). */
static void rotate(const double q[4], const double v[3], double out[3]) {
  double w = q[0], x = q[1], y = q[2], z = q[3];
  /* t = 2 (q.xyz x v); out = v + w t + q.xyz x t */
  double t[3] = {2 * (y * v[2] - z * v[1]), 2 * (z * v[0] - x * v[2]), 2 * (x * v[1] - y * v[0])};
  out[0] = v[0] + w * t[0] + (y * t[2] - z * t[1]);
  out[1] = v[1] + w * t[1] + (z * t[0] - x * t[2]);
  out[2] = v[2] + w * t[2] + (x * t[1] - y * t[0]);
}

int main(int argc, char **argv) {
  if (argc < 2) {
    fprintf(stderr, "usage: %s PACKAGE.fsp [STEPS] [OFFSET_MM] [INSTRUMENT]\n", argv[0]);
    return 2;
  }
  long steps = argc > 2 ? strtol(argv[2], NULL, 10) : 100;
  double offset_m = argc > 3 ? strtod(argv[3], NULL) * 1e-3 : 0.0;
  FissureScene *scene = NULL;
  if (!check(fissure_open(argv[1], FISSURE_BACKEND_CPU, &scene), "fissure_open")) return 1;
  FissureSceneInfo info;
  if (!check(fissure_info(scene, &info), "fissure_info")) return 1;
  if (info.num_instruments == 0) {
    fprintf(stderr, "%s has no instrument to drive\n", argv[1]);
    return 1;
  }
  uint64_t driven = 0;
  if (argc > 4 && !check(fissure_instrument_index(scene, argv[4], &driven), "fissure_instrument_index")) return 1;
  fprintf(stderr, "fissure %s: %llu nodes, %llu tets, %llu instruments, dt %g s\n", fissure_version(),
          (unsigned long long)info.num_nodes, (unsigned long long)info.num_tets,
          (unsigned long long)info.num_instruments, info.dt_s);
  printf("step,time_s,instrument,fx_n,fy_n,fz_n,contact_nodes,removed_total\n");
  for (long k = 0; k < steps; k++) {
    FissurePose pose;
    if (!check(fissure_scripted_pose(scene, driven, info.time_s + info.dt_s, &pose), "fissure_scripted_pose")) return 1;
    if (offset_m != 0.0) {
      const double z[3] = {0, 0, 1};
      double axis[3];
      rotate(pose.orientation_wxyz, z, axis);
      for (int i = 0; i < 3; i++) pose.position_m[i] += offset_m * axis[i];
    }
    if (!check(fissure_set_instrument_pose(scene, driven, &pose), "fissure_set_instrument_pose")) return 1;
    FissureStepReport report;
    if (!check(fissure_step(scene, &report), "fissure_step")) return 1;
    info.time_s = report.time_s;
    for (uint64_t i = 0; i < info.num_instruments; i++) {
      const char *name = NULL;
      FissureWrench w;
      if (!check(fissure_instrument_name(scene, i, &name), "fissure_instrument_name")) return 1;
      if (!check(fissure_instrument_wrench(scene, i, &w), "fissure_instrument_wrench")) return 1;
      printf("%llu,%.17g,%s,%.17g,%.17g,%.17g,%llu,%llu\n", (unsigned long long)report.step, report.time_s, name,
             w.force_n[0], w.force_n[1], w.force_n[2], (unsigned long long)report.contact_nodes,
             (unsigned long long)report.removed_total);
    }
  }
  const uint32_t *tris = NULL;
  uint64_t count = 0, version = 0;
  if (!check(fissure_boundary(scene, &tris, NULL, &count, &version), "fissure_boundary")) return 1;
  fprintf(stderr, "boundary: %llu triangles (version %llu)\n", (unsigned long long)count, (unsigned long long)version);
  fissure_free(scene);
  return 0;
}
