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
 * The motor controller (dsPic) is configured at start with K-Team's documented values
 * (kh4server.c, initMot: kh4_SetPositionMargin(20), kh4_ConfigurePID(10, 5, 1),
 * kh4_SetSpeedProfile(3, 0, 20, 1, 400)), then put in Speed mode with both set-points 0; at exit
 * both set-points are 0 and the mode Idle. Every libkhepera call's return is checked: a failed
 * set or get gets "!,robot,..." (never "d" or an unfilled reading), a failed set is followed by
 * a stop, retried until it succeeds. kh4_release is left to the atexit handler kh4_init
 * registers (it must run once). Nothing in the loop blocks: sockets and stderr are
 * non-blocking, log lines wait in a buffer that the loop writes out as stderr takes them.
 * Clients are accepted from the --allow addresses only (loopback when none is given).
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
 * - a line with a byte outside printable ASCII (a NUL, a control byte; tab and one trailing CR
 *   excepted) is refused whole: nothing before the byte is executed.
 * Log lines go to stderr, one per event, prefixed "khepera-server: ".
 */
#define _POSIX_C_SOURCE 200809L
#include <arpa/inet.h>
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
#define MAX_IDLE_MS 3600000 /* --idle-timeout-ms: at most an hour */
#define MAX_DIGITS 6
#define MAX_CLIENTS_LIMIT 64
#define MAX_ALLOW 16
#define OUT_CAPACITY 65536 /* per-client reply buffer; past it a client is not read */
#define LOG_CAPACITY 65536 /* log lines waiting for stderr */
#define POLL_MS 10
#define STOP_TRIES 3     /* a failed stop is tried this often at once, then every POLL_MS */
#define LINGER_MS 1000   /* a connection the server closes is drained this long for a FIN */

/* K-Team's motor controller settings (libkhepera src/tests/kh4server.c, initMot). */
#define KH4_POSITION_MARGIN 20
#define KH4_PID_KP 10
#define KH4_PID_KI 5
#define KH4_PID_KD 1
#define KH4_ACC_INC 3
#define KH4_ACC_DIV 0
#define KH4_MIN_SPEED_ACC 20
#define KH4_MIN_SPEED_DEC 1
#define KH4_MAX_SPEED 400

/* Reply texts of a failed libkhepera call (twin/lab/robot_protocol.py holds the same). */
#define SET_FAILED_STOPPED "kh4_set_speed failed: the wheels were stopped"
#define SET_FAILED_RETRYING "kh4_set_speed failed and so did the stop: the server retries it"
#define GET_FAILED "kh4_get_speed failed: no reading"
#define DENIED "this address may not command the robot (--allow)"

struct client {
  int fd;
  char name[64];
  char in[MAX_LINE_BYTES + 2];
  size_t in_len;
  char *out;
  size_t out_len;
  int timeout_ms; /* -1: the server's default */
  int closing;    /* close once the output is flushed */
  long long linger_until_ms; /* > 0: output flushed and shut down; drained until EOF */
  long long last_line_ms;    /* monotonic time of the last whole line (or of the accept) */
};

struct address {
  int family;
  unsigned char bytes[16];
};

static struct {
  const char *host;
  int port;
  int default_timeout_ms;
  int idle_timeout_ms; /* a connection with no whole line for this long is closed */
  int max_clients;
  const char *name;
  struct address allow[MAX_ALLOW];
  int allow_count; /* 0: loopback only */
} config = {"0.0.0.0", 50000, 1000, 30000, 10, "khepera4", {{0, {0}}}, 0};

static knet_dev_t *dsPic;
static struct client clients[MAX_CLIENTS_LIMIT];
static int listener = -1;
static int owner = -1;        /* index of the client that sent the last non-zero D, -1: none */
static int moving;            /* the set-points are not both zero (or not known to be) */
static int stop_pending;      /* a stop failed: it is retried every loop */
static long long deadline_ms; /* monotonic time of the command timeout, 0: not armed */
static int armed_timeout_ms;
static volatile sig_atomic_t quit;

/* ---- log: a buffer that stderr takes without blocking the loop --------------------------- */

static char log_text[LOG_CAPACITY];
static size_t log_len;
static unsigned long log_dropped;

static void log_flush(void) {
  while (log_len > 0) {
    ssize_t n = write(STDERR_FILENO, log_text, log_len);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return; /* EAGAIN: the rest waits for the next loop */
    memmove(log_text, log_text + n, log_len - (size_t)n);
    log_len -= (size_t)n;
  }
}

static void log_append(const char *text, size_t n) {
  if (log_len + n > sizeof log_text) {
    ++log_dropped;
    return;
  }
  memcpy(log_text + log_len, text, n);
  log_len += n;
}

static void logline(const char *format, ...) {
  char text[320];
  if (log_dropped > 0 && log_len + 80 <= sizeof log_text) {
    int n = snprintf(text, sizeof text, "khepera-server: %lu log lines dropped (stderr full)\n",
                     log_dropped);
    log_dropped = 0;
    log_append(text, (size_t)n);
  }
  int head = snprintf(text, sizeof text, "khepera-server: ");
  va_list args;
  va_start(args, format);
  int n = vsnprintf(text + head, sizeof text - (size_t)head - 1, format, args);
  va_end(args);
  if (n < 0) return;
  size_t len = (size_t)head + (size_t)n;
  if (len > sizeof text - 2) len = sizeof text - 2;
  text[len++] = '\n';
  log_append(text, len);
  log_flush();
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

static int set_nonblocking(int fd) {
  int flags = fcntl(fd, F_GETFL);
  if (flags < 0 || fcntl(fd, F_SETFL, flags | O_NONBLOCK) < 0) return -1;
  return 0;
}

/* ---- wheels: every libkhepera return checked --------------------------------------------- */

/* Both set-points to 0, tried STOP_TRIES times; 0 when it took, -1 (stop_pending) if not. */
static int stop_wheels(const char *why) {
  for (int i = 0; i < STOP_TRIES; ++i) {
    if (kh4_set_speed(0, 0, dsPic) >= 0) {
      int was = moving || stop_pending;
      moving = 0;
      owner = -1;
      stop_pending = 0;
      if (why != NULL && was) logline("wheels stopped: %s", why);
      return 0;
    }
  }
  if (!stop_pending) logline("kh4_set_speed(0, 0) failed %d times; retried every %d ms", STOP_TRIES,
                             POLL_MS);
  stop_pending = 1;
  moving = 1; /* not known to stand still */
  return -1;
}

/* Set-points (left, right) commanded by client `by`: 0; -1 the set failed and the wheels were
 * stopped; -2 the set failed and so did the stop (retried by the loop). */
static int set_wheels(int left, int right, int by) {
  if (left == 0 && right == 0) return stop_wheels(NULL) == 0 ? 0 : -2;
  if (kh4_set_speed(left, right, dsPic) < 0) {
    logline("kh4_set_speed(%d, %d) failed; stopping the wheels", left, right);
    return stop_wheels("kh4_set_speed failed") == 0 ? -1 : -2;
  }
  moving = 1;
  owner = by;
  return 0;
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
  char text[512];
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
  char text[400];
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

static void reply_set_failure(struct client *c, int status) {
  reply_error(c, "robot", "%s", status == -1 ? SET_FAILED_STOPPED : SET_FAILED_RETRYING);
}

/* ---- parsing ----------------------------------------------------------------------------- */

/* A field echoed in an error text: 'text', a byte outside printable ASCII (a tab) as \xHH, at
 * most `limit` bytes of the field (robot_protocol.quote does the same). */
static const char *quoted(const char *text, size_t limit, char *out, size_t size) {
  size_t n = 0;
  out[n++] = '\'';
  for (size_t i = 0; text[i] && i < limit && n + 6 < size; ++i) {
    unsigned char ch = (unsigned char)text[i];
    if (ch >= 0x20 && ch <= 0x7e)
      out[n++] = (char)ch;
    else
      n += (size_t)snprintf(out + n, size - n, "\\x%02x", ch);
  }
  out[n++] = '\'';
  out[n] = '\0';
  return out;
}

static int is_blank(char ch) { return ch == ' ' || ch == '\t'; }

static char *strip(char *s) {
  while (is_blank(*s)) ++s;
  char *end = s + strlen(s);
  while (end > s && is_blank(end[-1])) --end;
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
    char echo[4 * MAX_LINE_BYTES + 4];
    reply_error(c, "syntax", "%s = %s: must be an integer", name,
                quoted(text, MAX_LINE_BYTES, echo, sizeof echo));
    return -1;
  }
  if (*value > MAX_SPEED_UNITS || *value < -MAX_SPEED_UNITS) {
    reply_error(c, "range", "%s = %ld: must be within +-%d speed units", name, *value,
                MAX_SPEED_UNITS);
    return -1;
  }
  return 0;
}

/* 0 when every byte is printable ASCII or a tab; else the reply was sent. */
static int check_bytes(int index, const char *line, size_t len) {
  struct client *c = &clients[index];
  for (size_t i = 0; i < len; ++i) {
    if ((unsigned char)line[i] >= 0x80) {
      logline("%s: non-ASCII line", c->name);
      reply_error(c, "syntax", "commands are ASCII");
      return -1;
    }
  }
  for (size_t i = 0; i < len; ++i) {
    unsigned char ch = (unsigned char)line[i];
    if ((ch < 0x20 && ch != '\t') || ch == 0x7f) {
      logline("%s: control byte 0x%02x in a line", c->name, ch);
      reply_error(c, "syntax", "control byte 0x%02x: commands are printable ASCII", ch);
      return -1;
    }
  }
  return 0;
}

static void on_speeds_command(int index, long left, long right) {
  struct client *c = &clients[index];
  int status = set_wheels((int)left, (int)right, index);
  arm_timer();
  if (status != 0) {
    reply_set_failure(c, status);
    return;
  }
  reply(c, "d\n");
}

static void on_timeout_command(int index, const char *field) {
  struct client *c = &clients[index];
  long ms;
  if (parse_integer(field, &ms) != 0) {
    char echo[4 * MAX_LINE_BYTES + 4];
    reply_error(c, "syntax", "ms = %s: must be an integer",
                quoted(field, MAX_LINE_BYTES, echo, sizeof echo));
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
}

static void on_simple_command(int index, char letter) {
  struct client *c = &clients[index];
  if (letter == 'E') {
    int left = 0, right = 0;
    if (kh4_get_speed(&left, &right, dsPic) < 0) {
      logline("kh4_get_speed failed");
      reply_error(c, "robot", "%s", GET_FAILED);
      return;
    }
    reply(c, "e,%d,%d\n", left, right);
  } else if (letter == 'S') {
    int status = stop_wheels(NULL);
    arm_timer();
    if (status != 0) {
      reply_error(c, "robot", "%s", SET_FAILED_RETRYING);
      return;
    }
    reply(c, "s\n");
  } else {
    reply(c, "b,%d,%s\n", PROTOCOL_VERSION, config.name);
  }
}

/* Execute one line of `len` bytes (no terminator, one trailing \r removed). Every non-empty
 * line gets one reply. */
static void on_line(int index, char *line, size_t len) {
  struct client *c = &clients[index];
  if (check_bytes(index, line, len) != 0) return;
  line[len] = '\0';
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
    on_speeds_command(index, left, right);
  } else if (strcmp(letter, "T") == 0) {
    if (n != 2) {
      reply_error(c, "syntax", "expected T,<ms>");
      return;
    }
    on_timeout_command(index, fields[1]);
  } else if (strcmp(letter, "E") == 0 || strcmp(letter, "S") == 0 || strcmp(letter, "B") == 0) {
    if (n != 1) {
      reply_error(c, "syntax", "expected %s", letter);
      return;
    }
    on_simple_command(index, *letter);
  } else {
    char echo[4 * 12 + 4];
    quoted(letter, 12, echo, sizeof echo);
    logline("%s: unknown command %s", c->name, echo);
    reply_error(c, "unknown", "unknown command %s", echo);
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
    stop_wheels(text);
    arm_timer();
  }
  free(c->out);
  c->out = NULL;
}

/* The peer closed its side: stop the wheels if it commanded them, flush its replies, close. */
static void on_eof(int index) {
  struct client *c = &clients[index];
  if (owner == index) {
    char text[96];
    snprintf(text, sizeof text, "commanding client %s disconnected", c->name);
    stop_wheels(text);
    arm_timer();
  }
  c->closing = 1;
  c->linger_until_ms = -1; /* its side is closed already: no draining */
}

static int client_count(void) {
  int n = 0;
  for (int i = 0; i < config.max_clients; ++i) n += clients[i].fd >= 0;
  return n;
}

/* The peer's address, IPv4-mapped IPv6 as IPv4. */
static struct address peer_address(const struct sockaddr_storage *peer) {
  struct address a = {0, {0}};
  if (peer->ss_family == AF_INET) {
    a.family = AF_INET;
    memcpy(a.bytes, &((const struct sockaddr_in *)peer)->sin_addr, 4);
  } else if (peer->ss_family == AF_INET6) {
    const unsigned char *b = ((const struct sockaddr_in6 *)peer)->sin6_addr.s6_addr;
    static const unsigned char mapped[12] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0xff, 0xff};
    if (memcmp(b, mapped, 12) == 0) {
      a.family = AF_INET;
      memcpy(a.bytes, b + 12, 4);
    } else {
      a.family = AF_INET6;
      memcpy(a.bytes, b, 16);
    }
  }
  return a;
}

/* --allow's addresses, or loopback (127.0.0.0/8, ::1) when none was given. */
static int allowed(const struct address *a) {
  if (config.allow_count == 0) {
    static const unsigned char loop6[16] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1};
    if (a->family == AF_INET) return a->bytes[0] == 127;
    return a->family == AF_INET6 && memcmp(a->bytes, loop6, 16) == 0;
  }
  for (int i = 0; i < config.allow_count; ++i) {
    const struct address *b = &config.allow[i];
    if (b->family == a->family && memcmp(b->bytes, a->bytes, a->family == AF_INET ? 4 : 16) == 0)
      return 1;
  }
  return 0;
}

/* One reply to a connection that is not served, then a clean close. */
static void refuse(int fd, const char *text) {
  (void)!send(fd, text, strlen(text), MSG_NOSIGNAL);
  shutdown(fd, SHUT_WR);
  close(fd);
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
  struct address address = peer_address(&peer);
  if (!allowed(&address)) {
    logline("refusing %s: not in --allow%s", name, config.allow_count ? "" : " (loopback only)");
    refuse(fd, "!,denied," DENIED "\n");
    return;
  }
  int one = 1;
  if (setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one) != 0)
    logline("%s: TCP_NODELAY: %s (replies may be delayed)", name, strerror(errno));
  if (set_nonblocking(fd) != 0) {
    logline("refusing %s: cannot make its socket non-blocking: %s", name, strerror(errno));
    close(fd);
    return;
  }
  int slot = -1;
  for (int i = 0; i < config.max_clients && slot < 0; ++i)
    if (clients[i].fd < 0) slot = i;
  char *out = slot >= 0 ? malloc(OUT_CAPACITY) : NULL;
  if (out == NULL) {
    logline("refusing %s: %d clients already", name, client_count());
    refuse(fd, "!,busy,too many clients\n");
    return;
  }
  struct client *c = &clients[slot];
  memset(c, 0, sizeof *c);
  c->fd = fd;
  c->out = out;
  c->timeout_ms = -1;
  c->last_line_ms = now_ms();
  snprintf(c->name, sizeof c->name, "%s", name);
  logline("%s connected (%d clients)", name, client_count());
}

/* Drain a shut-down connection until its peer closes (a FIN, not an RST, on both sides). */
static void linger(int index) {
  struct client *c = &clients[index];
  char sink[512];
  for (;;) {
    ssize_t n = recv(c->fd, sink, sizeof sink, 0);
    if (n > 0) continue;
    if (n < 0 && errno == EINTR) continue;
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK) && now_ms() < c->linger_until_ms)
      return;
    drop(index, "closed by the server");
    return;
  }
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
  if (!c->closing) return;
  if (c->linger_until_ms < 0) {
    drop(index, "closed by the client");
    return;
  }
  shutdown(c->fd, SHUT_WR);
  c->linger_until_ms = now_ms() + LINGER_MS;
  linger(index);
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
    c->last_line_ms = now_ms();
    on_line(index, c->in, len);
    memmove(c->in, c->in + used, c->in_len - used);
    c->in_len -= used;
  }
}

static void read_input(int index) {
  struct client *c = &clients[index];
  if (c->linger_until_ms > 0) {
    linger(index);
    return;
  }
  for (;;) {
    size_t room = sizeof c->in - c->in_len;
    if (room == 0 || c->closing) return; /* complete lines wait for room in the reply buffer */
    ssize_t n = recv(c->fd, c->in + c->in_len, room, 0);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) return;
    if (n == 0) {
      process_input(index);
      on_eof(index);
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
    if (line > 0 && c->in[line - 1] == '\r') --line;
    if (line > MAX_LINE_BYTES) {
      too_long(index);
      return;
    }
    if (newline) return; /* complete lines wait for room in the reply buffer */
  }
}

/* ---- start-up and shut-down -------------------------------------------------------------- */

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
    if (setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one) != 0)
      logline("SO_REUSEADDR: %s", strerror(errno));
    if (bind(fd, a->ai_addr, a->ai_addrlen) != 0 || listen(fd, 16) != 0 ||
        set_nonblocking(fd) != 0) {
      logline("cannot listen on %s:%d: %s", config.host, config.port, strerror(errno));
      close(fd);
      fd = -1;
    }
  }
  freeaddrinfo(found);
  if (fd < 0) return -1;
  struct sockaddr_storage bound;
  socklen_t size = sizeof bound;
  char port_text[8] = "?";
  if (getsockname(fd, (struct sockaddr *)&bound, &size) != 0 ||
      getnameinfo((struct sockaddr *)&bound, size, NULL, 0, port_text, sizeof port_text,
                  NI_NUMERICSERV) != 0) {
    logline("cannot read the bound port: %s", strerror(errno));
    close(fd);
    return -1;
  }
  config.port = atoi(port_text);
  return fd;
}

/* K-Team's motor controller set-up, then Speed mode and both set-points 0; 0 on success. */
static int configure_motors(void) {
  if (kh4_SetPositionMargin(KH4_POSITION_MARGIN, dsPic) < 0) {
    logline("kh4_SetPositionMargin(%d) failed", KH4_POSITION_MARGIN);
    return -1;
  }
  if (kh4_ConfigurePID(KH4_PID_KP, KH4_PID_KI, KH4_PID_KD, dsPic) < 0) {
    logline("kh4_ConfigurePID(%d, %d, %d) failed", KH4_PID_KP, KH4_PID_KI, KH4_PID_KD);
    return -1;
  }
  if (kh4_SetSpeedProfile(KH4_ACC_INC, KH4_ACC_DIV, KH4_MIN_SPEED_ACC, KH4_MIN_SPEED_DEC,
                          KH4_MAX_SPEED, dsPic) < 0) {
    logline("kh4_SetSpeedProfile(%d, %d, %d, %d, %d) failed", KH4_ACC_INC, KH4_ACC_DIV,
            KH4_MIN_SPEED_ACC, KH4_MIN_SPEED_DEC, KH4_MAX_SPEED);
    return -1;
  }
  if (kh4_SetMode(kh4RegSpeed, dsPic) < 0) {
    logline("kh4_SetMode(kh4RegSpeed) failed");
    return -1;
  }
  if (stop_wheels(NULL) != 0) return -1;
  logline("motor controller: position margin %d, PID %d/%d/%d, speed profile %d/%d/%d/%d/%d, "
          "Speed mode", KH4_POSITION_MARGIN, KH4_PID_KP, KH4_PID_KI, KH4_PID_KD, KH4_ACC_INC,
          KH4_ACC_DIV, KH4_MIN_SPEED_ACC, KH4_MIN_SPEED_DEC, KH4_MAX_SPEED);
  return 0;
}

/* Both set-points 0 and the mode Idle, each tried STOP_TRIES times; 0 on success. */
static int release_motors(void) {
  int rc = stop_wheels(NULL) == 0 ? 0 : -1;
  int idle = -1;
  for (int i = 0; i < STOP_TRIES && idle < 0; ++i) idle = kh4_SetMode(kh4RegIdle, dsPic);
  if (idle < 0) {
    logline("kh4_SetMode(kh4RegIdle) failed %d times", STOP_TRIES);
    rc = -1;
  }
  if (rc != 0) logline("the motor controller may not be idle: check the robot");
  return rc;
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

/* --allow ADDR,ADDR,...: numeric IPv4 / IPv6 addresses. */
static int allow_argument(const char *text) {
  char copy[1024];
  if (strlen(text) >= sizeof copy) {
    fprintf(stderr, "khepera-server: --allow = %.40s...: too long\n", text);
    return -1;
  }
  strcpy(copy, text);
  config.allow_count = 0;
  for (char *item = strtok(copy, ","); item != NULL; item = strtok(NULL, ",")) {
    item = strip(item);
    struct address *a = &config.allow[config.allow_count];
    if (config.allow_count >= MAX_ALLOW) {
      fprintf(stderr, "khepera-server: --allow = %s: at most %d addresses\n", text, MAX_ALLOW);
      return -1;
    }
    if (inet_pton(AF_INET, item, a->bytes) == 1) {
      a->family = AF_INET;
    } else if (inet_pton(AF_INET6, item, a->bytes) == 1) {
      a->family = AF_INET6;
    } else {
      fprintf(stderr, "khepera-server: --allow = %s: '%s' is not a numeric IPv4 or IPv6 "
              "address\n", text, item);
      return -1;
    }
    ++config.allow_count;
  }
  if (config.allow_count == 0) {
    fprintf(stderr, "khepera-server: --allow = %s: give at least one address\n", text);
    return -1;
  }
  return 0;
}

static int parse_arguments(int argc, char *argv[]) {
  for (int i = 1; i < argc; ++i) {
    const char *option = argv[i];
    if (strcmp(option, "--help") == 0 || strcmp(option, "-h") == 0) {
      printf("usage: khepera-server [--host ADDR] [--port N] [--timeout-ms N] "
             "[--idle-timeout-ms N] [--max-clients N] [--name NAME] [--allow ADDR,ADDR,...]\n"
             "  --allow: the client addresses that may connect (default: loopback only)\n");
      exit(0);
    }
    if (i + 1 >= argc) {
      fprintf(stderr, "khepera-server: %s needs a value (see --help)\n", option);
      return -1;
    }
    const char *value = argv[++i];
    int ok = 0;
    if (strcmp(option, "--host") == 0) {
      if (!*value) {
        fprintf(stderr, "khepera-server: --host = '': give an address (0.0.0.0: every "
                "interface)\n");
        return -1;
      }
      config.host = value;
    } else if (strcmp(option, "--port") == 0) {
      ok = int_argument(option, value, 0, 65535, &config.port);
    } else if (strcmp(option, "--timeout-ms") == 0) {
      ok = int_argument(option, value, 1, MAX_TIMEOUT_MS, &config.default_timeout_ms);
    } else if (strcmp(option, "--idle-timeout-ms") == 0) {
      ok = int_argument(option, value, 1, MAX_IDLE_MS, &config.idle_timeout_ms);
    } else if (strcmp(option, "--max-clients") == 0) {
      ok = int_argument(option, value, 1, MAX_CLIENTS_LIMIT, &config.max_clients);
    } else if (strcmp(option, "--allow") == 0) {
      ok = allow_argument(value);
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

/* Idle connections (no whole line for --idle-timeout-ms) are closed, so that a few silent peers
 * cannot hold every slot; the commanding client is spared: its command timeout stops the wheels
 * first (as the Python endpoint does). */
static void close_idle(void) {
  long long now = now_ms();
  for (int i = 0; i < config.max_clients; ++i) {
    struct client *c = &clients[i];
    if (c->fd < 0 || c->linger_until_ms > 0 || i == owner) continue;
    if (now - c->last_line_ms >= config.idle_timeout_ms) {
      char why[64];
      snprintf(why, sizeof why, "idle: no line for %d ms", config.idle_timeout_ms);
      drop(i, why);
    }
  }
}

/* One pass of the loop: wait for the sockets (and stderr, if log lines wait), serve them. */
static void serve_once(void) {
  struct pollfd fds[MAX_CLIENTS_LIMIT + 2];
  int index_of[MAX_CLIENTS_LIMIT + 2];
  int n = 0;
  fds[n] = (struct pollfd){listener, POLLIN, 0};
  index_of[n++] = -1;
  for (int i = 0; i < config.max_clients; ++i) {
    struct client *c = &clients[i];
    if (c->fd < 0) continue;
    short events = c->out_len > 0 ? POLLOUT : 0;
    if (c->linger_until_ms > 0 || (!c->closing && c->out_len + 256 <= OUT_CAPACITY))
      events |= POLLIN;
    fds[n] = (struct pollfd){c->fd, events, 0};
    index_of[n++] = i;
  }
  int log_slot = -1;
  if (log_len > 0) {
    log_slot = n;
    fds[n] = (struct pollfd){STDERR_FILENO, POLLOUT, 0};
    index_of[n++] = -2;
  }
  int wait_ms = POLL_MS;
  if (deadline_ms > 0) {
    long long left = deadline_ms - now_ms();
    wait_ms = left < 0 ? 0 : (left < wait_ms ? (int)left : wait_ms);
  }
  int ready = poll(fds, (nfds_t)n, wait_ms);
  if (ready < 0 && errno != EINTR) {
    logline("poll: %s", strerror(errno));
    quit = 1;
    return;
  }
  for (int k = 1; ready > 0 && k < n; ++k) {
    int i = index_of[k];
    if (i < 0 || clients[i].fd < 0) continue;
    if (fds[k].revents & (POLLIN | POLLHUP | POLLERR)) read_input(i);
    if (clients[i].fd >= 0 && clients[i].linger_until_ms > 0) {
      linger(i);
      continue;
    }
    if (clients[i].fd >= 0) process_input(i); /* lines left over from a full reply buffer */
    if (clients[i].fd >= 0 && (clients[i].out_len > 0 || clients[i].closing)) flush_out(i);
  }
  for (int i = 0; i < config.max_clients; ++i) /* a linger's time limit */
    if (clients[i].fd >= 0 && clients[i].linger_until_ms > 0 &&
        now_ms() >= clients[i].linger_until_ms)
      drop(i, "closed by the server");
  close_idle();
  if (ready > 0 && (fds[0].revents & POLLIN)) accept_one();
  if (log_slot >= 0) log_flush();
  if (stop_pending) stop_wheels("the retried stop took");
  if (deadline_ms > 0 && now_ms() >= deadline_ms) {
    deadline_ms = 0;
    logline("timeout: wheels stopped: no D command for %d ms", armed_timeout_ms);
    stop_wheels(NULL);
  }
}

int main(int argc, char *argv[]) {
  if (parse_arguments(argc, argv) != 0) return 2;
  for (int i = 0; i < MAX_CLIENTS_LIMIT; ++i) clients[i].fd = -1;
  struct sigaction action = {0};
  action.sa_handler = on_signal;
  if (sigaction(SIGINT, &action, NULL) != 0 || sigaction(SIGTERM, &action, NULL) != 0 ||
      signal(SIGPIPE, SIG_IGN) == SIG_ERR) {
    fprintf(stderr, "khepera-server: cannot install the signal handlers: %s\n", strerror(errno));
    return 1;
  }
  /* kh4_init registers kh4_release with atexit: it runs once, when main returns. */
  if (kh4_init(0, NULL) != 0) {
    fprintf(stderr, "khepera-server: kh4_init failed\n");
    return 1;
  }
  dsPic = knet_open("Khepera4:dsPic", KNET_BUS_I2C, 0, NULL);
  if (dsPic == NULL) {
    fprintf(stderr, "khepera-server: knet_open(\"Khepera4:dsPic\") failed\n");
    return 1;
  }
  if (set_nonblocking(STDERR_FILENO) != 0)
    fprintf(stderr, "khepera-server: stderr stays blocking (%s): log lines may stall the loop\n",
            strerror(errno));
  int rc = 0;
  if (configure_motors() != 0) {
    logline("the motor controller could not be configured: not serving");
    rc = 1;
  } else if ((listener = open_listener()) < 0) {
    rc = 1;
  } else {
    logline("listening on %s:%d (timeout %d ms, %d clients, allowed: %s)", config.host,
            config.port, config.default_timeout_ms, config.max_clients,
            config.allow_count ? "--allow addresses" : "loopback only");
    while (!quit) serve_once();
    logline("shutting down: wheels to 0, motor controller idle");
    for (int i = 0; i < config.max_clients; ++i)
      if (clients[i].fd >= 0) drop(i, "server shutting down");
    close(listener);
  }
  if (release_motors() != 0) rc = 1;
  knet_close(dsPic);
  int flags = fcntl(STDERR_FILENO, F_GETFL); /* the last lines, blocking: nothing else runs */
  if (flags >= 0) (void)fcntl(STDERR_FILENO, F_SETFL, flags & ~O_NONBLOCK);
  log_flush();
  return rc;
}
