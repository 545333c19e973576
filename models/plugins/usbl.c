// SPDX-License-Identifier: Apache-2.0
// Copyright 2026 hetpg authors
//
// hetpg.usbl: an ultra-short-baseline (USBL) acoustic positioning sensor.
//
// Output (3 numbers): the position of the sensorised site (the vehicle's transponder) relative to
// the beacon site, in the world frame. Gaussian noise is added to the two horizontal coordinates
// only (the paper's "planar position variables", Sec. 3.1); depth is exact:
//
//   sigma(r) = alpha_a * exp(alpha_x * r^2),   r = horizontal distance transponder-beacon.
//
// Config attributes (each parsed once, in init, and range-checked; defaults in kUsblDefaults):
//   alpha_a    noise scale [m], finite, >= 0
//   alpha_x    noise growth [1/m^2], finite, >= 0
//   seed       integer in [0, 2^53), the noise stream at reset
//   beacon     name of the beacon site
//   max_range  largest r [m] at which readings must be finite, finite, > 0
// and together: every reading within max_range is finite, i.e. sigma(max_range) times the largest
// normal draw (8.57) is a finite double: alpha_x max_range^2 <= min(ln(DBL_MAX / (8.57 alpha_a)),
// ln(DBL_MAX) = 709.78). Beyond max_range the formula still applies, unchecked.
//
// Random numbers: counter-based. The plugin state (d->plugin_state, 2 numbers per instance) is
// [seed, counter], both exact integers stored as mjtNum. Every evaluation hashes (seed, counter)
// with SplitMix64 into two uniforms, turns them into two standard normals (Box-Muller) and
// increments the counter. So mj_resetData restores the same stream, a copied mjData continues
// identically, and a task reseeds an episode by writing a new seed into state[0] and 0 into
// state[1] after the reset (envs/common.py does this). No global rand().

#include <float.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <mujoco/mujoco.h>

#include "config.h"
#include "hetpg_plugins.h"

#define USBL_NSTATE 2
#define USBL_SEED_MAX 9007199254740992.0  // 2^53: largest range of exact integers in a double

// Defaults: Sec. 3.1's alpha_a = 1 m, alpha_x = 1e-4 m^-2.
// max_range: beyond any vehicle's reach in a default episode (point robot, full action: 1.65 km).
static const char* const kUsblNames[] = {"alpha_a", "alpha_x", "seed", "beacon", "max_range"};
static const char* const kUsblDefaults[] = {"1", "1e-4", "0", "beacon", "2000"};
_Static_assert(sizeof(kUsblNames) == sizeof(kUsblDefaults), "one default per attribute");
const HetpgAttributes hetpg_usbl_attributes = {
    HETPG_USBL_PLUGIN, sizeof(kUsblNames) / sizeof(kUsblNames[0]), kUsblNames, kUsblDefaults};

typedef struct {
  mjtNum alpha_a;
  mjtNum alpha_x;
  mjtNum seed;
  mjtNum max_range;
  int beacon_site;
  int site;        // transponder site
  int sensor_adr;  // address in d->sensordata
} UsblConfig;

static uint64_t splitmix64(uint64_t x) {
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31);
}

// Uniform on (0, 1]: never 0, so log() in Box-Muller stays finite.
static double uniform_open0(uint64_t key, uint64_t index) {
  uint64_t z = splitmix64(key ^ splitmix64(index));
  return ((double)(z >> 11) + 1.0) * (1.0 / USBL_SEED_MAX);  // 53 random bits
}

// Two independent standard normals for draw number `counter` of stream `seed`.
static void gaussian_pair(mjtNum seed, mjtNum counter, mjtNum out[2]) {
  uint64_t key = splitmix64((uint64_t)seed);
  uint64_t index = (uint64_t)counter;
  double u1 = uniform_open0(key, 2 * index);
  double u2 = uniform_open0(key, 2 * index + 1);
  double radius = sqrt(-2.0 * log(u1));
  double angle = 2 * mjPI * u2;
  out[0] = radius * cos(angle);
  out[1] = radius * sin(angle);
}

// Largest |standard normal| gaussian_pair returns: u1 >= 2^-53, so radius <= sqrt(2 * 53 ln 2).
static double largest_normal(void) { return sqrt(106.0 * log(2.0)); }

// Largest alpha_x * r^2 whose sigma, times the largest normal draw, is a finite double (and whose
// exp() is: alpha_a = 0 times an infinite exp() is NaN).
static double largest_exponent(mjtNum alpha_a) {
  double finite_exp = log(DBL_MAX);
  if (alpha_a <= 0) return finite_exp;
  return fmin(finite_exp, log(DBL_MAX / largest_normal()) - log(alpha_a));
}

// 1 when every reading within max_range is finite. sigma grows with r, so r = max_range bounds it.
static int usbl_noise_is_finite(const UsblConfig* cfg) {
  double exponent = cfg->alpha_x == 0 ? 0 : cfg->alpha_x * cfg->max_range * cfg->max_range;
  double sigma = cfg->alpha_a * exp(exponent);
  return exponent <= largest_exponent(cfg->alpha_a) && isfinite(sigma * largest_normal());
}

static int usbl_nstate(const mjModel* m, int instance) {
  (void)m;
  (void)instance;
  return USBL_NSTATE;
}

static int usbl_nsensordata(const mjModel* m, int instance, int sensor_id) {
  (void)m;
  (void)instance;
  (void)sensor_id;
  return 3;
}

static int find_sensor(const mjModel* m, int instance) {
  for (int i = 0; i < m->nsensor; ++i) {
    if (m->sensor_type[i] == mjSENS_PLUGIN && m->sensor_plugin[i] == instance) {
      return i;
    }
  }
  return -1;
}

static int usbl_init(const mjModel* m, mjData* d, int instance) {
  UsblConfig cfg;
  const HetpgAttributes* attributes = &hetpg_usbl_attributes;
  cfg.alpha_a = hetpg_read_number(m, instance, attributes, "alpha_a", 0.0, INFINITY);
  cfg.alpha_x = hetpg_read_number(m, instance, attributes, "alpha_x", 0.0, INFINITY);
  cfg.seed = hetpg_read_number(m, instance, attributes, "seed", 0.0, USBL_SEED_MAX - 1);
  if (cfg.seed != floor(cfg.seed)) {
    mju_error(HETPG_USBL_PLUGIN ": attribute 'seed' must be an integer in [0, 2^53), got %g",
              cfg.seed);
    return -1;
  }
  cfg.max_range = hetpg_read_number(m, instance, attributes, "max_range", -INFINITY, INFINITY);
  if (!(cfg.max_range > 0)) {
    mju_error(HETPG_USBL_PLUGIN ": attribute 'max_range' must be a finite number > 0 [m], got %g",
              cfg.max_range);
    return -1;
  }
  if (!usbl_noise_is_finite(&cfg)) {
    double exponent = largest_exponent(cfg.alpha_a);
    mju_error(HETPG_USBL_PLUGIN ": the noise sd alpha_a * exp(alpha_x * r^2) overflows within "
              "max_range = %g m (alpha_a = %g, alpha_x = %g); valid: alpha_x <= %.6g 1/m^2 at "
              "this alpha_a and max_range, or max_range <= %.6g m at this alpha_x",
              cfg.max_range, cfg.alpha_a, cfg.alpha_x, exponent / (cfg.max_range * cfg.max_range),
              sqrt(exponent / cfg.alpha_x));
    return -1;
  }

  const char* beacon = hetpg_read_text(m, instance, attributes, "beacon");
  cfg.beacon_site = mj_name2id(m, mjOBJ_SITE, beacon);
  if (cfg.beacon_site < 0) {
    mju_error(HETPG_USBL_PLUGIN ": attribute 'beacon' names site '%s', which the model does not "
              "have", beacon);
    return -1;
  }

  int sensor = find_sensor(m, instance);
  if (sensor < 0) {
    mju_error(HETPG_USBL_PLUGIN ": plugin instance %d is not used by any <sensor><plugin>",
              instance);
    return -1;
  }
  if (m->sensor_objtype[sensor] != mjOBJ_SITE || m->sensor_objid[sensor] < 0) {
    mju_error(HETPG_USBL_PLUGIN ": the sensor must be attached to a site (objtype=\"site\" "
              "objname=\"transponder\"); got objtype \"%s\"",
              mju_type2Str(m->sensor_objtype[sensor]));
    return -1;
  }
  cfg.site = m->sensor_objid[sensor];
  cfg.sensor_adr = m->sensor_adr[sensor];

  UsblConfig* stored = (UsblConfig*)malloc(sizeof(UsblConfig));
  if (!stored) {
    return -1;
  }
  *stored = cfg;
  d->plugin_data[instance] = (uintptr_t)stored;
  return 0;
}

static void usbl_destroy(mjData* d, int instance) {
  free((void*)d->plugin_data[instance]);
  d->plugin_data[instance] = 0;
}

static void usbl_reset(const mjModel* m, mjtNum* plugin_state, void* plugin_data, int instance) {
  (void)m;
  (void)instance;
  const UsblConfig* cfg = (const UsblConfig*)plugin_data;
  plugin_state[0] = cfg->seed;
  plugin_state[1] = 0;
}

static void usbl_compute(const mjModel* m, mjData* d, int instance, int capability_bit) {
  (void)capability_bit;
  const UsblConfig* cfg = (const UsblConfig*)d->plugin_data[instance];
  mjtNum* state = d->plugin_state + m->plugin_stateadr[instance];
  mjtNum* out = d->sensordata + cfg->sensor_adr;

  const mjtNum* transponder = d->site_xpos + 3 * cfg->site;
  const mjtNum* beacon = d->site_xpos + 3 * cfg->beacon_site;
  for (int k = 0; k < 3; ++k) {
    out[k] = transponder[k] - beacon[k];
  }

  // Sec. 3.1: sigma = alpha_a exp(alpha_x r^2) on the planar coordinates.
  mjtNum r2 = out[0] * out[0] + out[1] * out[1];
  mjtNum sigma = cfg->alpha_a * exp(cfg->alpha_x * r2);
  mjtNum normal[2];
  gaussian_pair(state[0], state[1], normal);
  out[0] += sigma * normal[0];
  out[1] += sigma * normal[1];
  state[1] += 1;
}

void hetpg_register_usbl(void) {
  mjpPlugin plugin;
  mjp_defaultPlugin(&plugin);
  plugin.name = HETPG_USBL_PLUGIN;
  plugin.capabilityflags |= mjPLUGIN_SENSOR;
  plugin.needstage = mjSTAGE_POS;
  plugin.nattribute = hetpg_usbl_attributes.nattribute;
  plugin.attributes = hetpg_usbl_attributes.names;
  plugin.nstate = usbl_nstate;
  plugin.nsensordata = usbl_nsensordata;
  plugin.init = usbl_init;
  plugin.destroy = usbl_destroy;
  plugin.reset = usbl_reset;
  plugin.compute = usbl_compute;
  mjp_registerPlugin(&plugin);
}
