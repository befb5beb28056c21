#!/usr/bin/env bash
# A client written from robot/PROTOCOL.md alone, with mosquitto_pub/mosquitto_sub: checks the
# robot's retained status, sends three servo commands and reads the telemetry that acks them.
#   drive_twin.sh HOST PORT ROBOT USER PASSWORD
set -euo pipefail
host=$1 port=$2 robot=$3 user=$4 pass=$5
mq=(-h "$host" -p "$port" -u "$user" -P "$pass")
topic=quaid/$robot

# Retained status: whoever subscribes gets it at once.
status=$(mosquitto_sub "${mq[@]}" -t "$topic/status" -C 1 -W 5)
echo "status: $status"
grep -q '"state":"online"' <<<"$status" || { echo "robot is not online"; exit 1; }

out=$(mktemp)
trap 'rm -f "$out"' EXIT
mosquitto_sub "${mq[@]}" -t "$topic/telemetry" -C 3 -W 10 >"$out" &
sub=$!
sleep 0.5   # let the subscription reach the broker (QoS 0 streams are not queued)

# epoch: this command stream's nonce, drawn at random (1..2^53-1); t_us: this client's own
# monotonic-enough clock in microseconds; seq from 1.
epoch=$(( $(od -An -N6 -tu8 /dev/urandom) + 1 ))
for seq in 1 2 3; do
  t_us=$(( $(date +%s%N) / 1000 ))
  mosquitto_pub "${mq[@]}" -t "$topic/cmd" -q 0 \
    -m "{\"v\":2,\"epoch\":$epoch,\"seq\":$seq,\"t_us\":$t_us,\"targets\":[0.0,0.1,0.0,0.1,0.0,0.1,0.0,0.1]}"
done
wait "$sub" || { echo "fewer than 3 telemetry samples arrived"; cat "$out"; exit 1; }

cat "$out"
test "$(wc -l <"$out")" -eq 3
for seq in 1 2 3; do
  grep -q "\"last_cmd_seq\":$seq" "$out" || { echo "command $seq was not acknowledged"; exit 1; }
done
grep -q '"positions":\[' "$out"
echo "acked 3"
