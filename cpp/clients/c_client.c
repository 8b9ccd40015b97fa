/* A client of fgrl-sim in C, from lcm-gen's C bindings and docs/simulator.md
 * alone: one reset, then lockstep steps with a constant command. It keeps the
 * simulator's interface usable from a language other than Python (the test
 * suite runs it, tests/test_sim_process.py).
 *
 *   fgrl-c-client URL PREFIX ROBOT STEPS V W X Y YAW GOAL_X GOAL_Y CX CY R
 *
 * Prints one JSON line: the steps done and the last odometry. Exit status 0
 * on success, 1 when the simulator rejects the reset or goes silent (5 s). */
#include <lcm/lcm.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/select.h>

#include "fgrl_msgs_episode_reset_t.h"
#include "fgrl_msgs_laser_scan_t.h"
#include "fgrl_msgs_odometry_t.h"
#include "fgrl_msgs_sim_status_t.h"
#include "fgrl_msgs_velocity_command_t.h"

typedef struct {
  const char *robot;
  int64_t episode_id;
  int status; /* 0 none yet, else the sim_status_t kind of the answer */
  char reason[256];
  int64_t scan_seq, odom_seq; /* newest of each, -1 none */
  fgrl_msgs_odometry_t odom;
} client_t;

static void on_status(const lcm_recv_buf_t *rbuf, const char *channel,
                      const fgrl_msgs_sim_status_t *m, void *user) {
  client_t *c = user;
  (void)rbuf;
  (void)channel;
  if (m->episode_id != c->episode_id)
    return;
  if (m->kind == FGRL_MSGS_SIM_STATUS_T_RESET_ACCEPTED ||
      m->kind == FGRL_MSGS_SIM_STATUS_T_RESET_REJECTED) {
    c->status = m->kind;
    snprintf(c->reason, sizeof c->reason, "%s", m->reason);
  }
}

static void on_scan(const lcm_recv_buf_t *rbuf, const char *channel,
                    const fgrl_msgs_laser_scan_t *m, void *user) {
  client_t *c = user;
  (void)rbuf;
  (void)channel;
  if (strcmp(m->robot, c->robot) == 0 && m->seq > c->scan_seq)
    c->scan_seq = m->seq;
}

static void on_odom(const lcm_recv_buf_t *rbuf, const char *channel,
                    const fgrl_msgs_odometry_t *m, void *user) {
  client_t *c = user;
  (void)rbuf;
  (void)channel;
  if (strcmp(m->robot, c->robot) == 0 && m->seq > c->odom_seq) {
    c->odom_seq = m->seq;
    c->odom = *m;
    c->odom.robot = NULL; /* owned by the decoder; not needed here */
  }
}

/* Handles messages until done(c) or 5 s pass; 0 when done. */
static int wait_until(lcm_t *lcm, client_t *c, int (*done)(const client_t *),
                      int64_t want) {
  for (int waited_ms = 0; waited_ms < 5000;) {
    if (done(c) && (want < 0 || (c->scan_seq >= want && c->odom_seq >= want)))
      return 0;
    if (lcm_handle_timeout(lcm, 10) == 0)
      waited_ms += 10;
  }
  return done(c) ? 0 : 1;
}

static int answered(const client_t *c) {
  return c->status != 0 &&
         (c->status == FGRL_MSGS_SIM_STATUS_T_RESET_REJECTED ||
          (c->scan_seq >= 0 && c->scan_seq == c->odom_seq));
}
static int always(const client_t *c) {
  (void)c;
  return 1;
}

int main(int argc, char **argv) {
  if (argc != 15) {
    fprintf(stderr, "usage: fgrl-c-client URL PREFIX ROBOT STEPS V W X Y YAW "
                    "GOAL_X GOAL_Y CX CY R\n");
    return 2;
  }
  const char *prefix = argv[2];
  client_t c = {.robot = argv[3], .scan_seq = -1, .odom_seq = -1};
  const int steps = atoi(argv[4]);
  const double v = atof(argv[5]), w = atof(argv[6]);
  lcm_t *lcm = lcm_create(argv[1]);
  if (!lcm) {
    fprintf(stderr, "fgrl-c-client: cannot open LCM at %s\n", argv[1]);
    return 1;
  }
  char channel[256];
  snprintf(channel, sizeof channel, "%s/SIM/STATUS", prefix);
  fgrl_msgs_sim_status_t_subscribe(lcm, channel, on_status, &c);
  snprintf(channel, sizeof channel, "%s/%s/SCAN", prefix, c.robot);
  fgrl_msgs_laser_scan_t_subscribe(lcm, channel, on_scan, &c);
  snprintf(channel, sizeof channel, "%s/%s/ODOM", prefix, c.robot);
  fgrl_msgs_odometry_t_subscribe(lcm, channel, on_odom, &c);

  double ox[1] = {atof(argv[12])}, oy[1] = {atof(argv[13])};
  fgrl_msgs_obstacle_t obstacle = {.kind = FGRL_MSGS_OBSTACLE_T_CIRCLE,
                                   .radius = atof(argv[14]),
                                   .num_vertices = 1,
                                   .x = ox,
                                   .y = oy};
  fgrl_msgs_robot_start_t start = {.robot = (char *)c.robot,
                                   .x = atof(argv[7]),
                                   .y = atof(argv[8]),
                                   .yaw = atof(argv[9]),
                                   .goal_x = atof(argv[10]),
                                   .goal_y = atof(argv[11])};
  c.episode_id = 424242;
  fgrl_msgs_episode_reset_t reset = {.episode_id = c.episode_id,
                                     .arena_max_x = 10.0,
                                     .arena_max_y = 10.0,
                                     .num_obstacles = 1,
                                     .obstacles = &obstacle,
                                     .num_robots = 1,
                                     .robots = &start};
  snprintf(channel, sizeof channel, "%s/SIM/RESET", prefix);
  /* The reset is retransmitted until answered: a datagram may be lost. */
  for (int tries = 0; tries < 5 && !answered(&c); ++tries) {
    fgrl_msgs_episode_reset_t_publish(lcm, channel, &reset);
    for (int k = 0; k < 100 && !answered(&c); ++k)
      lcm_handle_timeout(lcm, 10);
  }
  if (c.status != FGRL_MSGS_SIM_STATUS_T_RESET_ACCEPTED) {
    fprintf(stderr, "fgrl-c-client: reset %s%s\n",
            c.status ? "rejected: " : "unanswered", c.reason);
    return 1;
  }
  snprintf(channel, sizeof channel, "%s/%s/CMD", prefix, c.robot);
  int done = 0;
  for (; done < steps; ++done) {
    const int64_t seq = c.scan_seq;
    fgrl_msgs_velocity_command_t cmd = {.robot = (char *)c.robot,
                                        .answers_seq = seq,
                                        .hold_steps = 1,
                                        .v = v,
                                        .w = w};
    fgrl_msgs_velocity_command_t_publish(lcm, channel, &cmd);
    if (wait_until(lcm, &c, always, seq + 1) != 0)
      break;
  }
  printf("{\"steps\": %d, \"seq\": %lld, \"x\": %.17g, \"y\": %.17g, "
         "\"yaw\": %.17g}\n",
         done, (long long)c.odom_seq, c.odom.x, c.odom.y, c.odom.yaw);
  lcm_destroy(lcm);
  return done == steps ? 0 : 1;
}
