/*
 * Host shim of libkhepera's motor calls: the wheels live in another process.
 *
 * With KH4_SHIM=HOST:PORT in the environment, knet_open("Khepera4:dsPic", ...) connects a TCP
 * socket there (the twin's wheel bus, twin/standin/robot_server_c.py) and every motor call
 * becomes one request line answered by one reply line, so a call returns only once the twin
 * applied it:
 *
 *     kh4_set_speed(l, r)               ->  "W,<l>,<r>\n"          <-  "w\n"
 *     kh4_get_speed(&l, &r)             ->  "R\n"                  <-  "r,<l>,<r>\n"
 *     kh4_SetMode(m)                    ->  "M,<m>\n"              <-  "m\n"
 *     kh4_SetPositionMargin(m)          ->  "C,<m>\n"              <-  "c\n"
 *     kh4_ConfigurePID(p, i, d)         ->  "P,<p>,<i>,<d>\n"      <-  "p\n"
 *     kh4_SetSpeedProfile(a, b, c, d, s)->  "F,<a>,<b>,<c>,<d>,<s>\n"  <-  "f\n"
 *
 * A reply must come within SHIM_TIMEOUT_MS (as an I2C transfer fails instead of hanging);
 * else, or on any other reply, the call fails. Without KH4_SHIM the wheels are ideal and
 * in-process: kh4_get_speed returns the set-points (enough to try the server by hand with nc).
 * Every call returns < 0 on failure, as libkhepera's do.
 *
 * Fault injection, for the tests of the server's failure paths: KH4_SHIM_FAIL is a
 * comma-separated list of CALL@N or CALL@N-M (the Nth, or Nth to Mth, call fails, counting
 * from 1) or CALL (every call fails), CALL one of set, get, mode, margin, pid, profile, open;
 * e.g. KH4_SHIM_FAIL=set@2,get@1-3.
 *
 * As K-Team's, kh4_init registers kh4_release with atexit. The shim logs each kh4_release on
 * stderr ("kh4_shim: kh4_release #N"), so a test sees a second one.
 */
#include <errno.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <unistd.h>

#include "khepera/khepera.h"

#define SHIM_TIMEOUT_MS 200
#define MAX_FAULTS 16

struct knet_dev_s {
  int fd; /* wheel bus socket, -1 for the in-process ideal wheels */
  int left, right;
  int mode;
  char pending[128]; /* bytes received after the last reply line */
  size_t pending_len;
};

enum call { CALL_SET, CALL_GET, CALL_MODE, CALL_MARGIN, CALL_PID, CALL_PROFILE, CALL_OPEN,
            CALL_KINDS };
static const char *const call_names[CALL_KINDS] = {"set", "get", "mode", "margin", "pid",
                                                   "profile", "open"};

static struct {
  int kind;
  long first, last;
} faults[MAX_FAULTS];
static int fault_count;
static long calls[CALL_KINDS];
static int initialised;
static int releases;

static void parse_faults(void) {
  const char *spec = getenv("KH4_SHIM_FAIL");
  fault_count = 0;
  if (spec == NULL || !*spec) return;
  char copy[512];
  snprintf(copy, sizeof copy, "%s", spec);
  for (char *item = strtok(copy, ","); item != NULL && fault_count < MAX_FAULTS;
       item = strtok(NULL, ",")) {
    char *at = strchr(item, '@');
    long first = 1, last = -1;
    if (at != NULL) {
      *at = '\0';
      char *dash = strchr(at + 1, '-');
      first = strtol(at + 1, NULL, 10);
      last = dash ? strtol(dash + 1, NULL, 10) : first;
    }
    int kind = -1;
    for (int k = 0; k < CALL_KINDS; ++k)
      if (strcmp(item, call_names[k]) == 0) kind = k;
    if (kind < 0) {
      fprintf(stderr, "kh4_shim: KH4_SHIM_FAIL: unknown call '%s' (ignored)\n", item);
      continue;
    }
    faults[fault_count].kind = kind;
    faults[fault_count].first = first;
    faults[fault_count].last = last;
    ++fault_count;
  }
}

/* Count a call of `kind`; 1 when KH4_SHIM_FAIL makes this one fail. */
static int injected(int kind) {
  long n = ++calls[kind];
  for (int i = 0; i < fault_count; ++i) {
    if (faults[i].kind != kind) continue;
    if (faults[i].last < 0 ? n >= faults[i].first : (n >= faults[i].first && n <= faults[i].last)) {
      fprintf(stderr, "kh4_shim: injected failure of %s call #%ld\n", call_names[kind], n);
      return 1;
    }
  }
  return 0;
}

void kh4_release(void) {
  ++releases;
  fprintf(stderr, "kh4_shim: kh4_release #%d%s\n", releases,
          releases > 1 ? " (called more than once: kh4_init registered it with atexit)" : "");
  initialised = 0;
}

int kh4_init(int argc, char *argv[]) {
  (void)argc;
  (void)argv;
  parse_faults();
  initialised = 1;
  atexit(kh4_release); /* as K-Team's kh4_init does */
  return 0;
}

static int connect_bus(const char *spec) {
  char host[256];
  const char *colon = strrchr(spec, ':');
  if (colon == NULL || colon == spec || (size_t)(colon - spec) >= sizeof host) return -1;
  memcpy(host, spec, (size_t)(colon - spec));
  host[colon - spec] = '\0';
  struct addrinfo hints = {0}, *found = NULL;
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  if (getaddrinfo(host, colon + 1, &hints, &found) != 0) return -1;
  int fd = -1;
  for (struct addrinfo *a = found; a != NULL; a = a->ai_next) {
    fd = socket(a->ai_family, a->ai_socktype, a->ai_protocol);
    if (fd < 0) continue;
    if (connect(fd, a->ai_addr, a->ai_addrlen) == 0) break;
    close(fd);
    fd = -1;
  }
  freeaddrinfo(found);
  if (fd < 0) return -1;
  int one = 1;
  struct timeval limit = {0, SHIM_TIMEOUT_MS * 1000};
  if (setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one) != 0 ||
      setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &limit, sizeof limit) != 0 ||
      setsockopt(fd, SOL_SOCKET, SO_SNDTIMEO, &limit, sizeof limit) != 0) {
    close(fd);
    return -1;
  }
  return fd;
}

knet_dev_t *knet_open(const char *device, int preferred_bus, int argc, char *argv[]) {
  (void)argc;
  (void)argv;
  if (!initialised || strcmp(device, "Khepera4:dsPic") != 0 || preferred_bus != KNET_BUS_I2C)
    return NULL;
  if (injected(CALL_OPEN)) return NULL;
  knet_dev_t *dev = calloc(1, sizeof *dev);
  if (dev == NULL) return NULL;
  dev->fd = -1;
  const char *spec = getenv("KH4_SHIM");
  if (spec != NULL && *spec) {
    dev->fd = connect_bus(spec);
    if (dev->fd < 0) {
      fprintf(stderr, "kh4_shim: cannot reach the wheel bus at %s\n", spec);
      free(dev);
      return NULL;
    }
  }
  return dev;
}

void knet_close(knet_dev_t *dev) {
  if (dev == NULL) return;
  if (dev->fd >= 0) close(dev->fd);
  free(dev);
}

/* One request line, one reply line (at most `size` bytes, newline stripped); reads in chunks,
 * keeping what follows the line, each wait bounded by SHIM_TIMEOUT_MS. */
static int transact(knet_dev_t *dev, const char *request, char *reply, size_t size) {
  size_t len = strlen(request), sent = 0;
  while (sent < len) {
    ssize_t n = send(dev->fd, request + sent, len - sent, MSG_NOSIGNAL);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return -1;
    sent += (size_t)n;
  }
  for (;;) {
    char *newline = memchr(dev->pending, '\n', dev->pending_len);
    if (newline != NULL) {
      size_t line = (size_t)(newline - dev->pending);
      if (line + 1 > size) return -1;
      memcpy(reply, dev->pending, line);
      reply[line] = '\0';
      dev->pending_len -= line + 1;
      memmove(dev->pending, newline + 1, dev->pending_len);
      return 0;
    }
    if (dev->pending_len == sizeof dev->pending) return -1;
    ssize_t n = recv(dev->fd, dev->pending + dev->pending_len,
                     sizeof dev->pending - dev->pending_len, 0);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return -1; /* closed, or no reply within SHIM_TIMEOUT_MS */
    dev->pending_len += (size_t)n;
  }
}

/* A request whose reply is the single letter `ack`. */
static int command(knet_dev_t *dev, int kind, const char *request, char ack) {
  if (dev == NULL || injected(kind)) return -1;
  if (dev->fd < 0) return 0;
  char reply[32];
  return transact(dev, request, reply, sizeof reply) == 0 && reply[0] == ack && !reply[1] ? 0
                                                                                         : -1;
}

int kh4_SetMode(int regtype, knet_dev_t *dev) {
  char request[32];
  snprintf(request, sizeof request, "M,%d\n", regtype);
  int rc = command(dev, CALL_MODE, request, 'm');
  if (rc == 0) dev->mode = regtype;
  return rc;
}

int kh4_SetPositionMargin(int margin, knet_dev_t *dev) {
  char request[32];
  snprintf(request, sizeof request, "C,%d\n", margin);
  return command(dev, CALL_MARGIN, request, 'c');
}

int kh4_ConfigurePID(char kp, char ki, char kd, knet_dev_t *dev) {
  char request[48];
  snprintf(request, sizeof request, "P,%d,%d,%d\n", kp, ki, kd);
  return command(dev, CALL_PID, request, 'p');
}

int kh4_SetSpeedProfile(char accinc, char accdiv, char mindacc, char mindec, int max_speed,
                        knet_dev_t *dev) {
  char request[64];
  snprintf(request, sizeof request, "F,%d,%d,%d,%d,%d\n", accinc, accdiv, mindacc, mindec,
           max_speed);
  return command(dev, CALL_PROFILE, request, 'f');
}

int kh4_set_speed(int left, int right, knet_dev_t *dev) {
  char request[48];
  snprintf(request, sizeof request, "W,%d,%d\n", left, right);
  int rc = command(dev, CALL_SET, request, 'w');
  if (rc == 0) {
    dev->left = left;
    dev->right = right;
  }
  return rc;
}

int kh4_get_speed(int *left, int *right, knet_dev_t *dev) {
  if (dev == NULL || injected(CALL_GET)) return -1;
  if (dev->fd < 0) {
    *left = dev->left;
    *right = dev->right;
    return 0;
  }
  char reply[64];
  int l, r;
  if (transact(dev, "R\n", reply, sizeof reply) != 0) return -1;
  if (sscanf(reply, "r,%d,%d", &l, &r) != 2) return -1;
  *left = l;
  *right = r;
  return 0;
}
