// SPDX-License-Identifier: Apache-2.0
// Copyright 2026 hetpg authors
//
// hetpg.hydrodynamics: body-frame linear + quadratic damping and velocity couplings of a marine
// vehicle, as a MuJoCo passive-force plugin attached to the vehicle body.
//
// With nu = (u, v, w, p, q, r) the body-frame linear and angular velocity, the plugin applies
// the body-frame acceleration (paper Sec. 3.5 and Wang & Clark's VideoRay Pro III model)
//
//   a_k = linear[k] nu_k + quadratic[k] nu_k |nu_k|      k = 0..5
//   a_0 += coupling[0] v r,   a_1 += coupling[1] u r
//
// as a force F = mass * a_lin and torque tau = I a_ang (principal inertia of the body). MuJoCo's
// rigid-body dynamics add their own velocity products (u_dot = F/m + r v, v_dot = F/m - r u, and
// the gyroscopic omega x I omega). rigidbody="keep" (default) leaves them in: right when the
// coefficients describe forces on a rigid hull, as for the USV, whose strong sway drag supplies
// the centripetal force of a turn. rigidbody="cancel" adds m omega x v and omega x I omega so
// that the body-frame accelerations are exactly the model above, which is the form the paper
// writes for the AUV (its coupling coefficients already contain the rigid-body terms).
//
// Config attributes (parsed once, in init; defaults in kHydroDefaults):
//   linear     6 numbers <= 0 [1/s]
//   quadratic  6 numbers <= 0 [1/m, 1/rad]
//   coupling   2 finite numbers [-]
//   rigidbody  "keep" or "cancel"
// The body's inertial frame must coincide with its body frame (ipos 0, no iquat rotation).

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <mujoco/mujoco.h>

#include "config.h"
#include "hetpg_plugins.h"

static const char* const kHydroNames[] = {"linear", "quadratic", "coupling", "rigidbody"};
static const char* const kHydroDefaults[] = {"0 0 0 0 0 0", "0 0 0 0 0 0", "0 0", "keep"};
_Static_assert(sizeof(kHydroNames) == sizeof(kHydroDefaults), "one default per attribute");
const HetpgAttributes hetpg_hydrodynamics_attributes = {
    HETPG_HYDRODYNAMICS_PLUGIN, sizeof(kHydroNames) / sizeof(kHydroNames[0]), kHydroNames,
    kHydroDefaults};

typedef struct {
  mjtNum linear[6];
  mjtNum quadratic[6];
  mjtNum coupling[2];
  int cancel_rigidbody;
  int body;
} HydroConfig;

static int hydro_nstate(const mjModel* m, int instance) {
  (void)m;
  (void)instance;
  return 0;
}

static int hydro_init(const mjModel* m, mjData* d, int instance) {
  const HetpgAttributes* attributes = &hetpg_hydrodynamics_attributes;
  HydroConfig cfg;
  hetpg_read_vector(m, instance, attributes, "linear", 6, -INFINITY, 0, cfg.linear);
  hetpg_read_vector(m, instance, attributes, "quadratic", 6, -INFINITY, 0, cfg.quadratic);
  hetpg_read_vector(m, instance, attributes, "coupling", 2, -INFINITY, INFINITY, cfg.coupling);

  const char* mode = hetpg_read_text(m, instance, attributes, "rigidbody");
  if (strcmp(mode, "keep") == 0) {
    cfg.cancel_rigidbody = 0;
  } else if (strcmp(mode, "cancel") == 0) {
    cfg.cancel_rigidbody = 1;
  } else {
    mju_error(HETPG_HYDRODYNAMICS_PLUGIN ": attribute 'rigidbody' must be 'keep' or 'cancel', "
              "got '%s'", mode);
    return -1;
  }

  cfg.body = -1;
  for (int i = 1; i < m->nbody; ++i) {
    if (m->body_plugin[i] == instance) {
      cfg.body = i;
      break;
    }
  }
  if (cfg.body < 0) {
    mju_error(HETPG_HYDRODYNAMICS_PLUGIN ": the plugin must be instantiated inside a <body> "
              "(not the world)");
    return -1;
  }
  const mjtNum* ipos = m->body_ipos + 3 * cfg.body;
  const mjtNum* iquat = m->body_iquat + 4 * cfg.body;
  if (fabs(ipos[0]) + fabs(ipos[1]) + fabs(ipos[2]) > 1e-12 || fabs(iquat[0] - 1) > 1e-12) {
    mju_error(HETPG_HYDRODYNAMICS_PLUGIN ": body %d must have its inertial frame at the body "
              "frame (<inertial pos=\"0 0 0\"> with no rotation)", cfg.body);
    return -1;
  }

  HydroConfig* stored = (HydroConfig*)malloc(sizeof(HydroConfig));
  if (!stored) {
    return -1;
  }
  *stored = cfg;
  d->plugin_data[instance] = (uintptr_t)stored;
  return 0;
}

static void hydro_destroy(mjData* d, int instance) {
  free((void*)d->plugin_data[instance]);
  d->plugin_data[instance] = 0;
}

static void hydro_reset(const mjModel* m, mjtNum* plugin_state, void* plugin_data, int instance) {
  (void)m;
  (void)plugin_state;
  (void)plugin_data;
  (void)instance;
}

static void cross(const mjtNum a[3], const mjtNum b[3], mjtNum out[3]) {
  out[0] = a[1] * b[2] - a[2] * b[1];
  out[1] = a[2] * b[0] - a[0] * b[2];
  out[2] = a[0] * b[1] - a[1] * b[0];
}

static void hydro_compute(const mjModel* m, mjData* d, int instance, int capability_bit) {
  (void)capability_bit;
  const HydroConfig* cfg = (const HydroConfig*)d->plugin_data[instance];
  const int b = cfg->body;

  // Body-frame velocity: res = (omega, v), mj_objectVelocity's rot:lin order.
  mjtNum res[6];
  mj_objectVelocity(m, d, mjOBJ_BODY, b, res, 1);
  const mjtNum nu[6] = {res[3], res[4], res[5], res[0], res[1], res[2]};

  mjtNum acc[6];
  for (int k = 0; k < 6; ++k) {
    acc[k] = cfg->linear[k] * nu[k] + cfg->quadratic[k] * nu[k] * fabs(nu[k]);
  }
  acc[0] += cfg->coupling[0] * nu[1] * nu[5];  // a1 v r
  acc[1] += cfg->coupling[1] * nu[0] * nu[5];  // b1 u r

  const mjtNum mass = m->body_mass[b];
  const mjtNum* inertia = m->body_inertia + 3 * b;
  mjtNum force_local[3], torque_local[3];
  for (int k = 0; k < 3; ++k) {
    force_local[k] = mass * acc[k];
    torque_local[k] = inertia[k] * acc[3 + k];
  }
  if (cfg->cancel_rigidbody) {
    const mjtNum* omega = res;
    const mjtNum* vel = res + 3;
    mjtNum wxv[3], iw[3], wxiw[3];
    cross(omega, vel, wxv);
    for (int k = 0; k < 3; ++k) iw[k] = inertia[k] * omega[k];
    cross(omega, iw, wxiw);
    for (int k = 0; k < 3; ++k) {
      force_local[k] += mass * wxv[k];
      torque_local[k] += wxiw[k];
    }
  }

  mjtNum force[3], torque[3];
  mju_mulMatVec3(force, d->xmat + 9 * b, force_local);
  mju_mulMatVec3(torque, d->xmat + 9 * b, torque_local);
  mj_applyFT(m, d, force, torque, d->xipos + 3 * b, b, d->qfrc_passive);
}

void hetpg_register_hydrodynamics(void) {
  mjpPlugin plugin;
  mjp_defaultPlugin(&plugin);
  plugin.name = HETPG_HYDRODYNAMICS_PLUGIN;
  plugin.capabilityflags |= mjPLUGIN_PASSIVE;
  plugin.nattribute = hetpg_hydrodynamics_attributes.nattribute;
  plugin.attributes = hetpg_hydrodynamics_attributes.names;
  plugin.nstate = hydro_nstate;
  plugin.init = hydro_init;
  plugin.destroy = hydro_destroy;
  plugin.reset = hydro_reset;
  plugin.compute = hydro_compute;
  mjp_registerPlugin(&plugin);
}
