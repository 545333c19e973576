// Shared declarations of the hetpg MuJoCo plugin library (hetpg.usbl, hetpg.hydrodynamics).
#ifndef HETPG_PLUGINS_H_
#define HETPG_PLUGINS_H_

#include <mujoco/mujoco.h>

// Reads config attribute `name` of plugin instance `instance` as one finite number in
// [lo, hi]; returns `fallback` when the attribute is absent or empty. Anything else is an
// mju_error that names the plugin and the attribute.
mjtNum hetpg_read_number(const mjModel* m, int instance, const char* plugin, const char* name,
                         mjtNum fallback, mjtNum lo, mjtNum hi);

// Reads exactly `n` finite numbers (space separated) into `out`; `fallback` (n numbers) when
// absent. Each value must lie in [lo, hi].
void hetpg_read_vector(const mjModel* m, int instance, const char* plugin, const char* name,
                       int n, const mjtNum* fallback, mjtNum lo, mjtNum hi, mjtNum* out);

void hetpg_register_usbl(void);
void hetpg_register_hydrodynamics(void);

#endif  // HETPG_PLUGINS_H_
