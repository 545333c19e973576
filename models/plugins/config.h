// SPDX-License-Identifier: Apache-2.0
// Copyright 2026 hetpg authors
//
// Config reading shared by the hetpg plugins: each attribute parsed once, range-checked, and an
// mju_error naming the plugin and the attribute for anything else. Depends on MuJoCo only; the
// plugins include it, never the other way round.
#ifndef HETPG_CONFIG_H_
#define HETPG_CONFIG_H_

#include <mujoco/mujoco.h>

// A plugin's config attributes: `names` in the order MuJoCo stores their values (m->plugin_attr,
// NUL-separated) and, for each, the text an absent or empty value stands for.
typedef struct {
  const char* plugin;
  int nattribute;
  const char* const* names;
  const char* const* defaults;
} HetpgAttributes;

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

#endif  // HETPG_CONFIG_H_
