// Library entry points: plugin registration at load time and the MuJoCo version the library
// was compiled against (envs/_plugins.py compares it with mujoco.mj_version() before loading).
#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdlib.h>

#include <mujoco/mujoco.h>

#include "hetpg_plugins.h"

// Exported for the Python loader; read with ctypes before mj_loadPluginLibrary.
int hetpg_mujoco_version_header(void) { return mjVERSION_HEADER; }

static const char* parse_one(const char* s, mjtNum* value, int* ok) {
  char* end = NULL;
  errno = 0;
  double v = strtod(s, &end);
  *ok = (end != s) && errno == 0 && isfinite(v);
  *value = v;
  return end;
}

static int is_blank(const char* s) {
  while (*s) {
    if (!isspace((unsigned char)*s)) return 0;
    ++s;
  }
  return 1;
}

mjtNum hetpg_read_number(const mjModel* m, int instance, const char* plugin, const char* name,
                         mjtNum fallback, mjtNum lo, mjtNum hi) {
  mjtNum value = fallback;
  hetpg_read_vector(m, instance, plugin, name, 1, &fallback, lo, hi, &value);
  return value;
}

void hetpg_read_vector(const mjModel* m, int instance, const char* plugin, const char* name,
                       int n, const mjtNum* fallback, mjtNum lo, mjtNum hi, mjtNum* out) {
  const char* text = mj_getPluginConfig(m, instance, name);
  if (!text || is_blank(text)) {
    for (int i = 0; i < n; ++i) out[i] = fallback[i];
    return;
  }
  const char* cursor = text;
  for (int i = 0; i < n; ++i) {
    int ok = 0;
    cursor = parse_one(cursor, out + i, &ok);
    if (!ok) {
      mju_error("%s: attribute '%s' must be %d finite number(s), got '%s'", plugin, name, n,
                text);
      return;
    }
    if (out[i] < lo || out[i] > hi) {
      mju_error("%s: attribute '%s' must lie in [%g, %g], got %g", plugin, name, lo, hi, out[i]);
      return;
    }
  }
  if (!is_blank(cursor)) {
    mju_error("%s: attribute '%s' must be %d finite number(s), got '%s'", plugin, name, n, text);
  }
}

mjPLUGIN_LIB_INIT(hetpg_plugins) {
  hetpg_register_usbl();
  hetpg_register_hydrodynamics();
}
