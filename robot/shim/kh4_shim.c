/*
 * Host shim of libkhepera's motor calls: the wheels live in another process.
 *
 * With KH4_SHIM=HOST:PORT in the environment, knet_open("Khepera4:dsPic", ...) connects a TCP
 * socket there (the twin's wheel bus, twin/lab/robot_server_c.py) and every motor call becomes
 * one request line answered by one reply line, so a call returns only once the twin applied it:
 *
 *     kh4_set_speed(l, r)   ->  "W,<l>,<r>\n"   <-  "w\n"
 *     kh4_get_speed(&l, &r) ->  "R\n"           <-  "r,<l>,<r>\n"
 *     kh4_SetMode(m)        ->  "M,<m>\n"       <-  "m\n"
 *
 * Without KH4_SHIM the wheels are ideal and in-process: kh4_get_speed returns the set-points
 * (enough to try the server by hand with nc). Every call returns < 0 on failure, as libkhepera.
 */
#include <errno.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <unistd.h>

#include "khepera/khepera.h"

struct knet_dev_s {
  int fd;        /* wheel bus socket, -1 for the in-process ideal wheels */
  int left, right;
  int mode;
};

static int initialised;

int kh4_init(int argc, char *argv[]) {
  (void)argc;
  (void)argv;
  initialised = 1;
  return 0;
}

void kh4_release(void) { initialised = 0; }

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
  if (fd >= 0) {
    int one = 1;
    setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
  }
  return fd;
}

knet_dev_t *knet_open(const char *device, int preferred_bus, int argc, char *argv[]) {
  (void)preferred_bus;
  (void)argc;
  (void)argv;
  if (!initialised || strcmp(device, "Khepera4:dsPic") != 0) return NULL;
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

/* One request line, one reply line (at most `size` bytes, newline stripped). */
static int transact(knet_dev_t *dev, const char *request, char *reply, size_t size) {
  size_t len = strlen(request), sent = 0;
  while (sent < len) {
    ssize_t n = send(dev->fd, request + sent, len - sent, MSG_NOSIGNAL);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return -1;
    sent += (size_t)n;
  }
  size_t got = 0;
  while (got + 1 < size) {
    ssize_t n = recv(dev->fd, reply + got, 1, 0);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return -1;
    if (reply[got] == '\n') {
      reply[got] = '\0';
      return 0;
    }
    got += 1;
  }
  return -1;
}

int kh4_SetMode(int mode, knet_dev_t *dev) {
  if (dev == NULL) return -1;
  dev->mode = mode;
  if (dev->fd < 0) return 0;
  char request[32], reply[32];
  snprintf(request, sizeof request, "M,%d\n", mode);
  return transact(dev, request, reply, sizeof reply) == 0 && reply[0] == 'm' ? 0 : -1;
}

int kh4_set_speed(int left, int right, knet_dev_t *dev) {
  if (dev == NULL) return -1;
  dev->left = left;
  dev->right = right;
  if (dev->fd < 0) return 0;
  char request[48], reply[32];
  snprintf(request, sizeof request, "W,%d,%d\n", left, right);
  return transact(dev, request, reply, sizeof reply) == 0 && reply[0] == 'w' ? 0 : -1;
}

int kh4_get_speed(int *left, int *right, knet_dev_t *dev) {
  if (dev == NULL) return -1;
  if (dev->fd < 0) {
    *left = dev->left;
    *right = dev->right;
    return 0;
  }
  char reply[64];
  if (transact(dev, "R\n", reply, sizeof reply) != 0) return -1;
  return sscanf(reply, "r,%d,%d", left, right) == 2 ? 0 : -1;
}
