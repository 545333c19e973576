// SPDX-License-Identifier: Apache-2.0
// Copyright 2026 hetpg authors
//
// The plugins of the hetpg MuJoCo plugin library (hetpg.usbl, hetpg.hydrodynamics): their names,
// their declared config attributes and their registration, which register.c calls at load time.
#ifndef HETPG_PLUGINS_H_
#define HETPG_PLUGINS_H_

#include "config.h"

// Registered plugin names; envs/_plugins.py holds the same two strings and checks on load that
// the library defines them.
#define HETPG_USBL_PLUGIN "hetpg.usbl"
#define HETPG_HYDRODYNAMICS_PLUGIN "hetpg.hydrodynamics"

extern const HetpgAttributes hetpg_usbl_attributes;
extern const HetpgAttributes hetpg_hydrodynamics_attributes;

void hetpg_register_usbl(void);
void hetpg_register_hydrodynamics(void);

#endif  // HETPG_PLUGINS_H_
