/*
 * khepera-server: the robot side of docs/robot-protocol.md (version 1) over libkhepera.
 *
 * One process, one poll() loop, no threads. TCP port 50000 by default, TCP_NODELAY, up to 10
 * clients (the 11th gets "!,busy,..." and is closed), ASCII lines of at most 64 bytes:
 *
 *     D,<left>,<right>  -> d            kh4_set_speed(left, right, dsPic), |v| <= 1200 units
 *     E                 -> e,<l>,<r>    kh4_get_speed(&l, &r, dsPic)
 *     S                 -> s            kh4_set_speed(0, 0, dsPic)
 *     B                 -> b,1,<name>
 *     T,<ms>            -> t,<ms>       this client's command timeout [ms], 0..60000, 0: none
 *
 * Safety (the protocol's section "Safety behaviour"):
 * - command timeout: a non-zero D arms a deadline of the commanding client's own timeout (its
 *   last T, else the server's --timeout-ms, which must be > 0); S or D,0,0 from anyone cancels
 *   it; at the deadline both wheels are set to 0. A T from a client that does not command the
 *   wheels applies to its own future commands only: no client can loosen the timeout that
 *   guards another client's command.
 * - stop on disconnect: when the client that sent the last non-zero D goes, the wheels stop.
 * - bad input gets an error reply; a line over 64 bytes closes that connection only.
 * - the wheels are set to 0 at start and at exit (SIGINT, SIGTERM).
 * Log lines go to stderr, one per event, prefixed "khepera-server: ".
 */
#define _POSIX_C_SOURCE 200809L
#include <arpa/inet.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include <khepera/khepera.h>

#define PROTOCOL_VERSION 1
#define MAX_LINE_BYTES 64
#define MAX_SPEED_UNITS 1200
#define MAX_TIMEOUT_MS 60000
#define MAX_DIGITS 6
#define MAX_CLIENTS_LIMIT 64
#define OUT_CAPACITY 65536 /* per-client reply buffer; past it a client is not read */
#define POLL_MS 10

struct client {
  int fd;
  char name[64];
  char in[MAX_LINE_BYTES + 2];
  size_t in_len;
  char *out;
  size_t out_len;
  int timeout_ms; /* -1: the server's default */
  int closing;    /* close once the output is flushed */
};

static struct {
  const char *host;
  int port;
  int default_timeout_ms;
  int max_clients;
  const char *name;
} config = {"0.0.0.0", 50000, 1000, 10, "khepera4"};

static knet_dev_t *dsPic;
static struct client clients[MAX_CLIENTS_LIMIT];
static int listener = -1;
static int owner = -1;        /* index of the client that sent the last non-zero D, -1: none */
static int moving;            /* the set-points are not both zero */
static long long deadline_ms; /* monotonic time of the command timeout, 0: not armed */
static int armed_timeout_ms;
static volatile sig_atomic_t quit;

static void logline(const char *format, ...) {
  char text[256];
  va_list args;
  va_start(args, format);
  vsnprintf(text, sizeof text, format, args);
  va_end(args);
  fprintf(stderr, "khepera-server: %s\n", text);
  fflush(stderr);
}

static long long now_ms(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (long long)t.tv_sec * 1000 + t.tv_nsec / 1000000;
}

static void on_signal(int sig) {
  (void)sig;
  quit = 1;
}

/* ---- wheels ------------------------------------------------------------------------------ */

static void set_wheels(int left, int right, int by, const char *why) {
  int was_moving = moving;
  if (kh4_set_speed(left, right, dsPic) < 0) logline("kh4_set_speed(%d, %d) failed", left, right);
  moving = left != 0 || right != 0;
  owner = moving ? by : -1;
  if (why != NULL && was_moving && !moving) logline("wheels stopped: %s", why);
}

static int effective_timeout_ms(int index) {
  int own = index >= 0 ? clients[index].timeout_ms : -1;
  return own >= 0 ? own : config.default_timeout_ms;
}

static void arm_timer(void) {
  deadline_ms = 0;
  if (!moving || owner < 0) return;
  armed_timeout_ms = effective_timeout_ms(owner);
  if (armed_timeout_ms > 0) deadline_ms = now_ms() + armed_timeout_ms;
}

/* ---- replies ----------------------------------------------------------------------------- */

static void reply(struct client *c, const char *format, ...) {
  char text[160];
  va_list args;
  va_start(args, format);
  int n = vsnprintf(text, sizeof text, format, args);
  va_end(args);
  if (n < 0) return;
  if ((size_t)n >= sizeof text) n = sizeof text - 1;
  if (c->out_len + (size_t)n > OUT_CAPACITY) { /* cannot happen: lines stop being read first */
    c->closing = 1;
    return;
  }
  memcpy(c->out + c->out_len, text, (size_t)n);
  c->out_len += (size_t)n;
}

/* "!,<code>,<text>": commas and line breaks in the text become ';' and ' ' (one field). */
static void reply_error(struct client *c, const char *code, const char *format, ...) {
  char text[128];
  va_list args;
  va_start(args, format);
  vsnprintf(text, sizeof text, format, args);
  va_end(args);
  for (char *p = text; *p; ++p) {
    if (*p == ',') *p = ';';
    if (*p == '\n' || *p == '\r') *p = ' ';
  }
  reply(c, "!,%s,%s\n", code, text);
}

/* ---- parsing ----------------------------------------------------------------------------- */

/* Python's str.strip() whitespace for ASCII: \t \n \v \f \r, 0x1c-0x1f and space. */
static int is_space(char ch) {
  return ch == ' ' || (ch >= '\t' && ch <= '\r') || (ch >= 0x1c && ch <= 0x1f);
}

static char *strip(char *s) {
  while (is_space(*s)) ++s;
  char *end = s + strlen(s);
  while (end > s && is_space(end[-1])) --end;
  *end = '\0';
  return s;
}

/* A decimal integer with an optional sign and 1..6 digits; 0 on success. */
static int parse_integer(const char *text, long *value) {
  const char *body = (*text == '+' || *text == '-') ? text + 1 : text;
  size_t digits = strlen(body);
  if (digits == 0 || digits > MAX_DIGITS) return -1;
  for (const char *p = body; *p; ++p)
    if (*p < '0' || *p > '9') return -1;
  char *end = NULL;
  *value = strtol(text, &end, 10);
  return *end == '\0' ? 0 : -1;
}

static int speed_field(struct client *c, const char *text, const char *name, long *value) {
  if (parse_integer(text, value) != 0) {
    reply_error(c, "syntax", "%s = '%.16s': must be an integer", name, text);
    return -1;
  }
  if (*value > MAX_SPEED_UNITS || *value < -MAX_SPEED_UNITS) {
    reply_error(c, "range", "%s = %ld: must be within +-%d speed units", name, *value,
                MAX_SPEED_UNITS);
    return -1;
  }
  return 0;
}

/* Execute one line (no terminator, \r removed). Every non-empty line gets one reply. */
static void on_line(int index, char *line) {
  struct client *c = &clients[index];
  for (const char *p = line; *p; ++p) {
    if ((unsigned char)*p >= 0x80) {
      logline("%s: non-ASCII line", c->name);
      reply_error(c, "syntax", "commands are ASCII");
      return;
    }
  }
  char *text = strip(line);
  if (*text == '\0') return;
  char *fields[4];
  int n = 0;
  for (char *p = text;; ++n) {
    char *comma = strchr(p, ',');
    if (n < 4) fields[n] = p;
    if (comma == NULL) {
      ++n;
      break;
    }
    *comma = '\0';
    p = comma + 1;
  }
  for (int i = 0; i < n && i < 4; ++i) fields[i] = strip(fields[i]);
  const char *letter = fields[0];
  if (strcmp(letter, "D") == 0) {
    long left, right;
    if (n != 3) {
      reply_error(c, "syntax", "expected D,<left>,<right>");
      return;
    }
    if (speed_field(c, fields[1], "left", &left) || speed_field(c, fields[2], "right", &right))
      return;
    set_wheels((int)left, (int)right, index, NULL);
    arm_timer();
    reply(c, "d\n");
  } else if (strcmp(letter, "T") == 0) {
    long ms;
    if (n != 2) {
      reply_error(c, "syntax", "expected T,<ms>");
      return;
    }
    if (parse_integer(fields[1], &ms) != 0) {
      reply_error(c, "syntax", "ms = '%.16s': must be an integer", fields[1]);
      return;
    }
    if (ms < 0 || ms > MAX_TIMEOUT_MS) {
      reply_error(c, "range", "ms = %ld: must be within [0; %d]", ms, MAX_TIMEOUT_MS);
      return;
    }
    c->timeout_ms = (int)ms;
    logline("%s: command timeout %ld ms%s", c->name, ms,
            index == owner ? "" : " (for its own commands)");
    if (index == owner) arm_timer();
    reply(c, "t,%ld\n", ms);
  } else if (strcmp(letter, "E") == 0 || strcmp(letter, "S") == 0 || strcmp(letter, "B") == 0) {
    if (n != 1) {
      reply_error(c, "syntax", "expected %s", letter);
      return;
    }
    if (*letter == 'E') {
      int left = 0, right = 0;
      if (kh4_get_speed(&left, &right, dsPic) < 0) logline("kh4_get_speed failed");
      reply(c, "e,%d,%d\n", left, right);
    } else if (*letter == 'S') {
      set_wheels(0, 0, -1, NULL);
      arm_timer();
      reply(c, "s\n");
    } else {
      reply(c, "b,%d,%s\n", PROTOCOL_VERSION, config.name);
    }
  } else {
    logline("%s: unknown command '%.12s'", c->name, letter);
    reply_error(c, "unknown", "unknown command '%.12s'", letter);
  }
}

/* ---- connections ------------------------------------------------------------------------- */

static void drop(int index, const char *why) {
  struct client *c = &clients[index];
  if (c->fd < 0) return;
  close(c->fd);
  c->fd = -1;
  logline("%s disconnected (%s)", c->name, why);
  if (owner == index) {
    char text[96];
    snprintf(text, sizeof text, "commanding client %s disconnected", c->name);
    set_wheels(0, 0, -1, text);
    arm_timer();
  }
  free(c->out);
  c->out = NULL;
}

static int client_count(void) {
  int n = 0;
  for (int i = 0; i < config.max_clients; ++i) n += clients[i].fd >= 0;
  return n;
}

static void accept_one(void) {
  struct sockaddr_storage peer;
  socklen_t size = sizeof peer;
  int fd = accept(listener, (struct sockaddr *)&peer, &size);
  if (fd < 0) return;
  char host[INET6_ADDRSTRLEN] = "?", port[8] = "?", name[64];
  getnameinfo((struct sockaddr *)&peer, size, host, sizeof host, port, sizeof port,
              NI_NUMERICHOST | NI_NUMERICSERV);
  snprintf(name, sizeof name, "%s:%s", host, port);
  int one = 1;
  setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
  fcntl(fd, F_SETFL, fcntl(fd, F_GETFL) | O_NONBLOCK);
  int slot = -1;
  for (int i = 0; i < config.max_clients && slot < 0; ++i)
    if (clients[i].fd < 0) slot = i;
  char *out = slot >= 0 ? malloc(OUT_CAPACITY) : NULL;
  if (out == NULL) {
    static const char busy[] = "!,busy,too many clients\n";
    logline("refusing %s: %d clients already", name, client_count());
    (void)!send(fd, busy, sizeof busy - 1, MSG_NOSIGNAL);
    shutdown(fd, SHUT_WR);
    close(fd);
    return;
  }
  struct client *c = &clients[slot];
  memset(c, 0, sizeof *c);
  c->fd = fd;
  c->out = out;
  c->timeout_ms = -1;
  snprintf(c->name, sizeof c->name, "%s", name);
  logline("%s connected (%d clients)", name, client_count());
}

static void flush_out(int index) {
  struct client *c = &clients[index];
  while (c->out_len > 0) {
    ssize_t n = send(c->fd, c->out, c->out_len, MSG_NOSIGNAL);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) return;
    if (n <= 0) {
      drop(index, "send failed");
      return;
    }
    memmove(c->out, c->out + n, c->out_len - (size_t)n);
    c->out_len -= (size_t)n;
  }
  if (c->closing) drop(index, "closed by the server");
}

static void too_long(int index) {
  struct client *c = &clients[index];
  logline("%s: line over %d bytes; closing", c->name, MAX_LINE_BYTES);
  reply_error(c, "toolong", "lines are at most %d bytes", MAX_LINE_BYTES);
  c->closing = 1;
  c->in_len = 0;
}

/* Split the input into lines and execute them, while the reply buffer has room. */
static void process_input(int index) {
  struct client *c = &clients[index];
  while (c->fd >= 0 && !c->closing && c->out_len + 256 <= OUT_CAPACITY) {
    char *newline = memchr(c->in, '\n', c->in_len);
    if (newline == NULL) break;
    size_t len = (size_t)(newline - c->in);
    size_t used = len + 1;
    if (len > 0 && c->in[len - 1] == '\r') --len;
    if (len > MAX_LINE_BYTES) {
      too_long(index);
      return;
    }
    c->in[len] = '\0';
    on_line(index, c->in);
    memmove(c->in, c->in + used, c->in_len - used);
    c->in_len -= used;
  }
}

static void read_input(int index) {
  struct client *c = &clients[index];
  for (;;) {
    size_t room = sizeof c->in - c->in_len;
    if (room == 0) return; /* complete lines wait for room in the reply buffer */
    ssize_t n = recv(c->fd, c->in + c->in_len, room, 0);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) return;
    if (n == 0) {
      drop(index, "closed by the client");
      return;
    }
    if (n < 0) {
      drop(index, strerror(errno));
      return;
    }
    c->in_len += (size_t)n;
    process_input(index);
    if (c->fd < 0 || c->closing) return;
    /* A line longer than 64 bytes (terminator excluded; a \r before the \n is not counted). */
    char *newline = memchr(c->in, '\n', c->in_len);
    size_t line = newline ? (size_t)(newline - c->in) : c->in_len;
    if (newline && line > 0 && c->in[line - 1] == '\r') --line;
    if (line > MAX_LINE_BYTES) {
      too_long(index);
      return;
    }
    if (newline) return; /* complete lines wait for room in the reply buffer */
  }
}

/* ---- start-up ---------------------------------------------------------------------------- */

static int open_listener(void) {
  struct addrinfo hints = {0}, *found = NULL;
  char port[16];
  snprintf(port, sizeof port, "%d", config.port);
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  hints.ai_flags = AI_PASSIVE | AI_NUMERICSERV;
  int rc = getaddrinfo(config.host, port, &hints, &found);
  if (rc != 0) {
    logline("cannot resolve %s: %s", config.host, gai_strerror(rc));
    return -1;
  }
  int fd = -1;
  for (struct addrinfo *a = found; a != NULL && fd < 0; a = a->ai_next) {
    fd = socket(a->ai_family, a->ai_socktype, a->ai_protocol);
    if (fd < 0) continue;
    int one = 1;
    setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    if (bind(fd, a->ai_addr, a->ai_addrlen) != 0 || listen(fd, 16) != 0) {
      logline("cannot listen on %s:%d: %s", config.host, config.port, strerror(errno));
      close(fd);
      fd = -1;
    }
  }
  freeaddrinfo(found);
  if (fd < 0) return -1;
  fcntl(fd, F_SETFL, fcntl(fd, F_GETFL) | O_NONBLOCK);
  struct sockaddr_storage bound;
  socklen_t size = sizeof bound;
  getsockname(fd, (struct sockaddr *)&bound, &size);
  char port_text[8] = "?";
  getnameinfo((struct sockaddr *)&bound, size, NULL, 0, port_text, sizeof port_text,
              NI_NUMERICSERV);
  config.port = atoi(port_text);
  return fd;
}

static int int_argument(const char *option, const char *text, long low, long high, int *out) {
  char *end = NULL;
  errno = 0;
  long value = strtol(text, &end, 10);
  if (errno != 0 || end == text || *end != '\0' || value < low || value > high) {
    fprintf(stderr, "khepera-server: %s = %s: must be an integer in [%ld, %ld]\n", option, text,
            low, high);
    return -1;
  }
  *out = (int)value;
  return 0;
}

static int parse_arguments(int argc, char *argv[]) {
  for (int i = 1; i < argc; ++i) {
    const char *option = argv[i];
    if (strcmp(option, "--help") == 0 || strcmp(option, "-h") == 0) {
      printf("usage: khepera-server [--host ADDR] [--port N] [--timeout-ms N] "
             "[--max-clients N] [--name NAME]\n");
      exit(0);
    }
    if (i + 1 >= argc) {
      fprintf(stderr, "khepera-server: %s needs a value (see --help)\n", option);
      return -1;
    }
    const char *value = argv[++i];
    int ok = 0;
    if (strcmp(option, "--host") == 0) {
      config.host = value;
    } else if (strcmp(option, "--port") == 0) {
      ok = int_argument(option, value, 0, 65535, &config.port);
    } else if (strcmp(option, "--timeout-ms") == 0) {
      ok = int_argument(option, value, 1, MAX_TIMEOUT_MS, &config.default_timeout_ms);
    } else if (strcmp(option, "--max-clients") == 0) {
      ok = int_argument(option, value, 1, MAX_CLIENTS_LIMIT, &config.max_clients);
    } else if (strcmp(option, "--name") == 0) {
      if (strchr(value, ',') || strchr(value, '\n') || strlen(value) > 32 || !*value) {
        fprintf(stderr, "khepera-server: --name = %s: 1..32 characters, no commas\n", value);
        return -1;
      }
      config.name = value;
    } else {
      fprintf(stderr, "khepera-server: unknown option %s (see --help)\n", option);
      return -1;
    }
    if (ok != 0) return -1;
  }
  return 0;
}

int main(int argc, char *argv[]) {
  if (parse_arguments(argc, argv) != 0) return 2;
  for (int i = 0; i < MAX_CLIENTS_LIMIT; ++i) clients[i].fd = -1;
  struct sigaction action = {0};
  action.sa_handler = on_signal;
  sigaction(SIGINT, &action, NULL);
  sigaction(SIGTERM, &action, NULL);
  signal(SIGPIPE, SIG_IGN);

  if (kh4_init(0, NULL) != 0) {
    logline("kh4_init failed");
    return 1;
  }
  dsPic = knet_open("Khepera4:dsPic", KNET_BUS_I2C, 0, NULL);
  if (dsPic == NULL) {
    logline("knet_open(\"Khepera4:dsPic\") failed");
    return 1;
  }
  kh4_SetMode(kh4RegSpeed, dsPic);
  set_wheels(0, 0, -1, NULL);
  listener = open_listener();
  if (listener < 0) {
    knet_close(dsPic);
    return 1;
  }
  logline("listening on %s:%d (timeout %d ms, %d clients)", config.host, config.port,
          config.default_timeout_ms, config.max_clients);

  struct pollfd fds[MAX_CLIENTS_LIMIT + 1];
  int index_of[MAX_CLIENTS_LIMIT + 1];
  while (!quit) {
    int n = 0;
    fds[n] = (struct pollfd){listener, POLLIN, 0};
    index_of[n++] = -1;
    for (int i = 0; i < config.max_clients; ++i) {
      struct client *c = &clients[i];
      if (c->fd < 0) continue;
      short events = c->out_len > 0 ? POLLOUT : 0;
      if (!c->closing && c->out_len + 256 <= OUT_CAPACITY) events |= POLLIN;
      fds[n] = (struct pollfd){c->fd, events, 0};
      index_of[n++] = i;
    }
    int wait_ms = POLL_MS;
    if (deadline_ms > 0) {
      long long left = deadline_ms - now_ms();
      wait_ms = left < 0 ? 0 : (left < wait_ms ? (int)left : wait_ms);
    }
    int ready = poll(fds, (nfds_t)n, wait_ms);
    if (ready < 0 && errno != EINTR) {
      logline("poll: %s", strerror(errno));
      break;
    }
    for (int k = 1; ready > 0 && k < n; ++k) {
      int i = index_of[k];
      if (clients[i].fd < 0) continue;
      if (fds[k].revents & (POLLIN | POLLHUP | POLLERR)) read_input(i);
      if (clients[i].fd >= 0) process_input(i); /* lines left over from a full reply buffer */
      if (clients[i].fd >= 0 && (clients[i].out_len > 0 || clients[i].closing)) flush_out(i);
    }
    if (ready > 0 && (fds[0].revents & POLLIN)) accept_one();
    if (deadline_ms > 0 && now_ms() >= deadline_ms) {
      deadline_ms = 0;
      logline("timeout: wheels stopped: no D command for %d ms", armed_timeout_ms);
      set_wheels(0, 0, -1, NULL);
    }
  }
  logline("shutting down: wheels to 0");
  set_wheels(0, 0, -1, NULL);
  for (int i = 0; i < config.max_clients; ++i)
    if (clients[i].fd >= 0) drop(i, "server shutting down");
  close(listener);
  knet_close(dsPic);
  kh4_release();
  return 0;
}
