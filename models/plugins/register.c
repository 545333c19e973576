// SPDX-License-Identifier: Apache-2.0
// Copyright 2026 hetpg authors
//
// Library entry points: plugin registration at load time, config reading shared by the plugins,
// and what the Python loader (envs/_plugins.py) reads with ctypes: the MuJoCo version the library
// was compiled against and each plugin's declared config attributes.
#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include <mujoco/mujoco.h>

#include "hetpg_plugins.h"

static const HetpgAttributes* const kPlugins[] = {&hetpg_usbl_attributes,
                                                  &hetpg_hydrodynamics_attributes};

int hetpg_mujoco_version_header(void) { return mjVERSION_HEADER; }

static const HetpgAttributes* find_plugin(const char* plugin) {
  for (size_t i = 0; plugin && i < sizeof(kPlugins) / sizeof(kPlugins[0]); ++i) {
    if (strcmp(kPlugins[i]->plugin, plugin) == 0) return kPlugins[i];
  }
  return NULL;
}

// Registry slot of `plugin` (what m->plugin holds for its instances); -1 when not registered.
int hetpg_plugin_slot(const char* plugin) {
  int slot = -1;
  mjp_getPlugin(plugin, &slot);
  return slot;
}

// Name of declared config attribute `index` of `plugin`; NULL past the last or for another plugin.
const char* hetpg_plugin_attribute(const char* plugin, int index) {
  const HetpgAttributes* attributes = find_plugin(plugin);
  if (!attributes || index < 0 || index >= attributes->nattribute) return NULL;
  return attributes->names[index];
}

// The text that an absent or empty attribute `index` of `plugin` stands for; NULL as above.
const char* hetpg_plugin_default(const char* plugin, int index) {
  const HetpgAttributes* attributes = find_plugin(plugin);
  if (!attributes || index < 0 || index >= attributes->nattribute) return NULL;
  return attributes->defaults[index];
}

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

const char* hetpg_read_text(const mjModel* m, int instance, const HetpgAttributes* attributes,
                            const char* name) {
  const char* text = mj_getPluginConfig(m, instance, name);
  if (text && !is_blank(text)) return text;
  for (int i = 0; i < attributes->nattribute; ++i) {
    if (strcmp(attributes->names[i], name) == 0) return attributes->defaults[i];
  }
  mju_error("%s: no config attribute '%s'", attributes->plugin, name);
  return "";
}

mjtNum hetpg_read_number(const mjModel* m, int instance, const HetpgAttributes* attributes,
                         const char* name, mjtNum lo, mjtNum hi) {
  mjtNum value = 0;
  hetpg_read_vector(m, instance, attributes, name, 1, lo, hi, &value);
  return value;
}

void hetpg_read_vector(const mjModel* m, int instance, const HetpgAttributes* attributes,
                       const char* name, int n, mjtNum lo, mjtNum hi, mjtNum* out) {
  const char* plugin = attributes->plugin;
  const char* text = hetpg_read_text(m, instance, attributes, name);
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
