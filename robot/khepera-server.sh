#!/bin/sh
# Start khepera-server on the Khepera IV in the background, its log in /tmp/khepera-server.log.
# Usage (on the robot): ./khepera-server.sh [start|stop|status] [extra khepera-server options]
# Defaults: every interface, port 50000, command timeout 1000 ms, 10 clients, and clients from
# loopback only: give the lab PC's address, e.g. ./khepera-server.sh start --allow 192.168.1.20
HERE=$(cd "$(dirname "$0")" && pwd)
BIN="$HERE/khepera-server"
PIDFILE=/tmp/khepera-server.pid
LOG=/tmp/khepera-server.log
case "${1:-start}" in
  start)
    [ $# -gt 0 ] && shift
    if [ -f "$PIDFILE" ] && kill -0 "$(cat "$PIDFILE")" 2>/dev/null; then
      echo "khepera-server already running (pid $(cat "$PIDFILE"))"; exit 0
    fi
    nohup "$BIN" --host 0.0.0.0 --port 50000 --timeout-ms 1000 "$@" >>"$LOG" 2>&1 &
    echo $! >"$PIDFILE"
    sleep 1
    if kill -0 "$(cat "$PIDFILE")" 2>/dev/null; then
      echo "khepera-server running (pid $(cat "$PIDFILE")), log $LOG"; tail -n 2 "$LOG"
    else
      echo "khepera-server failed to start:"; tail -n 5 "$LOG"; exit 1
    fi ;;
  stop)
    [ -f "$PIDFILE" ] && kill "$(cat "$PIDFILE")" 2>/dev/null && rm -f "$PIDFILE"
    echo "khepera-server stopped (the wheels were set to 0)" ;;
  status)
    if [ -f "$PIDFILE" ] && kill -0 "$(cat "$PIDFILE")" 2>/dev/null; then
      echo "running (pid $(cat "$PIDFILE"))"; tail -n 5 "$LOG"
    else
      echo "not running"; exit 1
    fi ;;
  *) echo "usage: $0 [start|stop|status] [khepera-server options]"; exit 2 ;;
esac
