#!/bin/sh
# Shore container: the recorder and the dashboard, side by side on one bus connection each.
# If either stops, stop the other too, so the container's restart policy brings both back.
set -eu
cormorant recorder --dir "${CORMORANT_RECORD__DIRECTORY:-/var/lib/cormorant/trials}" &
rec=$!
cormorant dashboard --host 0.0.0.0 --port "${PORT:-8000}" &
dash=$!
stopping=0
trap 'stopping=1; kill -TERM "$rec" "$dash" 2>/dev/null' TERM INT
# wait for the first to end (POSIX sh has no `wait -n`: poll)
while kill -0 "$rec" 2>/dev/null && kill -0 "$dash" 2>/dev/null; do
  sleep 1
done
kill -TERM "$rec" "$dash" 2>/dev/null || true
wait "$rec" 2>/dev/null || true
wait "$dash" 2>/dev/null || true
# asked to stop: success; one of the two died on its own: failure (the restart policy acts)
[ "$stopping" = 1 ] && exit 0
exit 1
