#!/usr/bin/env bash
# make_certs.sh DIR NAME[:CN][=SAN,...] ... : a CA in DIR (made once, reused) and an X.509 v3 certificate per NAME.
#
# The common name (CN, default NAME) is what the router's access control matches
# (deploy/zenoh/router-mtls-acl.json5: router, actor, replay, learner, evaluator). Writes DIR/ca.crt,
# DIR/ca.key and DIR/NAME.crt, DIR/NAME.key. The subjectAltName list after `=` defaults to DNS:NAME; a
# router's certificate names every host or address its clients dial, e.g.
#
#   scripts/make_certs.sh certs router=DNS:router,DNS:localhost,IP:127.0.0.1 actor replay learner evaluator
#   scripts/make_certs.sh certs rack1:router=DNS:rack1.example.org     # a second router: CN router
#
# Certificates are v3 with serverAuth and clientAuth: rustls (inside zenoh) refuses v1 certificates, which
# `openssl x509 -req` makes without an extension file, and reports it only as a connect timeout.
# Keys are P-256 EC in PKCS#8, unencrypted (mode 600): keep DIR private. DAYS (default 365) sets the lifetime.
set -euo pipefail

if [[ $# -lt 2 || "$1" == -* ]]; then
    echo "usage: $0 DIR NAME[:CN][=SAN,...] ...   (e.g. $0 certs router=DNS:router,IP:10.0.0.1 actor learner)" >&2
    exit 2
fi
command -v openssl >/dev/null || { echo "error: openssl is not installed" >&2; exit 2; }
dir=$1
shift
days=${DAYS:-365}
for spec in "$@"; do  # every name checked before anything is written
    name=${spec%%=*}
    for part in "${name%%:*}" "${name#*:}"; do
        if [[ ! "$part" =~ ^[A-Za-z0-9][A-Za-z0-9._-]*$ ]]; then
            echo "error: certificate name '$part' in '$spec' must be letters, digits, '.', '_' or '-'" >&2
            exit 2
        fi
    done
done
mkdir -p "$dir"
umask 077

if [[ ! -f "$dir/ca.crt" || ! -f "$dir/ca.key" ]]; then
    openssl req -x509 -new -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days "$days" \
        -subj "/CN=InstructioNet CA $(date -u +%Y%m%dT%H%M%S)-$RANDOM" \
        -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
        -keyout "$dir/ca.key" -out "$dir/ca.crt" 2>/dev/null
    chmod 644 "$dir/ca.crt"
    echo "made CA $dir/ca.crt"
fi

for spec in "$@"; do
    name=${spec%%=*}
    cn=${name#*:}
    name=${name%%:*}
    san="DNS:$name"
    [[ "$spec" == *=* ]] && san=${spec#*=}
    ext=$(mktemp)
    trap 'rm -f "$ext"' EXIT
    printf '%s\n' "basicConstraints=critical,CA:FALSE" "keyUsage=critical,digitalSignature,keyEncipherment" \
        "extendedKeyUsage=serverAuth,clientAuth" "subjectAltName=$san" >"$ext"
    openssl req -new -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -subj "/CN=$cn" \
        -keyout "$dir/$name.key" -out "$dir/$name.csr" 2>/dev/null
    openssl x509 -req -in "$dir/$name.csr" -CA "$dir/ca.crt" -CAkey "$dir/ca.key" -CAcreateserial \
        -days "$days" -extfile "$ext" -out "$dir/$name.crt" 2>/dev/null
    rm -f "$dir/$name.csr" "$ext"
    chmod 644 "$dir/$name.crt"
    echo "made $dir/$name.crt (CN=$cn, $san)"
done
