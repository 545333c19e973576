// SPDX-License-Identifier: Apache-2.0
// Copyright 2026 hetpg authors
//
// Library entry points: plugin registration at load time and what the Python loader
// (envs/_plugins.py) reads with ctypes: the MuJoCo version the library was compiled against and
// each plugin's declared config attributes. It depends on the plugins (hetpg_plugins.h); the
// plugins depend on the config readers (config.h), never on this file.
#include <stddef.h>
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

mjPLUGIN_LIB_INIT(hetpg_plugins) {
  hetpg_register_usbl();
  hetpg_register_hydrodynamics();
}
