// SPDX-License-Identifier: Apache-2.0
// Copyright 2026 hetpg authors
//
// The config readers declared in config.h.
#include "config.h"

#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include <mujoco/mujoco.h>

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
