// SPDX-License-Identifier: Apache-2.0
// Copyright 2026 hetpg authors
//
// Shared declarations of the hetpg MuJoCo plugin library (hetpg.usbl, hetpg.hydrodynamics).
#ifndef HETPG_PLUGINS_H_
#define HETPG_PLUGINS_H_

#include <mujoco/mujoco.h>

// Registered plugin names; envs/_plugins.py holds the same two strings and checks on load that
// the library defines them.
#define HETPG_USBL_PLUGIN "hetpg.usbl"
#define HETPG_HYDRODYNAMICS_PLUGIN "hetpg.hydrodynamics"

// A plugin's config attributes: `names` in the order MuJoCo stores their values (m->plugin_attr,
// NUL-separated) and, for each, the text an absent or empty value stands for.
typedef struct {
  const char* plugin;
  int nattribute;
  const char* const* names;
  const char* const* defaults;
} HetpgAttributes;

extern const HetpgAttributes hetpg_usbl_attributes;
extern const HetpgAttributes hetpg_hydrodynamics_attributes;

// Config attribute `name` of plugin instance `instance`, or its default when absent or blank.
const char* hetpg_read_text(const mjModel* m, int instance, const HetpgAttributes* attributes,
                            const char* name);

// Reads attribute `name` as one finite number in [lo, hi]. Anything else is an mju_error that
// names the plugin and the attribute.
mjtNum hetpg_read_number(const mjModel* m, int instance, const HetpgAttributes* attributes,
                         const char* name, mjtNum lo, mjtNum hi);

// Reads attribute `name` as exactly `n` finite numbers (space separated), each in [lo, hi].
void hetpg_read_vector(const mjModel* m, int instance, const HetpgAttributes* attributes,
                       const char* name, int n, mjtNum lo, mjtNum hi, mjtNum* out);

void hetpg_register_usbl(void);
void hetpg_register_hydrodynamics(void);

#endif  // HETPG_PLUGINS_H_
