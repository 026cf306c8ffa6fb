#!/bin/sh
# Make the TLS material for remote monitoring (deploy/zenoh/hub-remote.json5, monitor-remote.json5):
# a private CA, the robot's server certificate and one monitoring client certificate whose
# common name the robot's access control knows (follow-monitor).
#
#   deploy/tls/make-certs.sh OUT_DIR [ROBOT_HOSTNAME] [ROBOT_IP]
#
# Copy OUT_DIR/{ca.pem,robot.pem,robot-key.pem} to /etc/follow/tls/ on the robot and
# OUT_DIR/{ca.pem,monitor.pem,monitor-key.pem} to the monitoring station. Keep the CA key
# (ca-key.pem) off both machines.
set -eu
out=${1:?usage: make-certs.sh OUT_DIR [ROBOT_HOSTNAME] [ROBOT_IP]}
host=${2:-localhost}
ip=${3:-127.0.0.1}
days=825
mkdir -p "$out"
cd "$out"
umask 077
openssl req -x509 -newkey rsa:2048 -nodes -keyout ca-key.pem -out ca.pem -days "$days" \
    -subj "/CN=follow-robot-ca" -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
sign() {  # name common_name extensions
    openssl req -newkey rsa:2048 -nodes -keyout "$1-key.pem" -out "$1.csr" -subj "/CN=$2" 2>/dev/null
    printf '%s\n' "$3" > "$1.ext"
    openssl x509 -req -in "$1.csr" -CA ca.pem -CAkey ca-key.pem -CAcreateserial -out "$1.pem" -days "$days" \
        -extfile "$1.ext" 2>/dev/null
    rm -f "$1.csr" "$1.ext"
}
sign robot "$host" "subjectAltName=DNS:$host,IP:$ip
extendedKeyUsage=serverAuth,clientAuth"
sign monitor follow-monitor "extendedKeyUsage=clientAuth"
rm -f ca.srl
chmod 644 ca.pem robot.pem monitor.pem
echo "wrote $out: ca.pem robot.pem robot-key.pem monitor.pem monitor-key.pem (and ca-key.pem: keep it safe)"
