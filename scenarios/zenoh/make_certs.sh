#!/usr/bin/env bash
# Make a throwaway CA, a router certificate and a client certificate for zenoh TLS/mTLS.
# Usage: make_certs.sh OUTDIR [EXTRA_SAN ...]   e.g. make_certs.sh certs DNS:cloud.lab IP:10.0.0.5
# The router certificate always covers DNS:localhost and IP:127.0.0.1; pass the names
# the clients will dial (the host part of their tls/HOST:PORT endpoint) as EXTRA_SAN.
# The CA's private key never enters OUTDIR (the folder the processes mount): it is made in a private
# temporary folder and deleted once the two certificates are signed, so nothing can sign another.
set -euo pipefail
out=${1:?usage: make_certs.sh OUTDIR [EXTRA_SAN ...]}
shift
san="DNS:localhost,IP:127.0.0.1"
for name in "$@"; do san="$san,$name"; done
mkdir -p "$out"
cd "$out"
ca_dir=$(mktemp -d)  # mode 0700
trap 'rm -rf "$ca_dir"' EXIT
ec=(-newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes)
openssl req -x509 "${ec[@]}" -keyout "$ca_dir/ca.key" -out ca.pem -days 365 -subj "/CN=delaylab CA" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
sign() {  # sign NAME EXTENDED_KEY_USAGE SUBJECT_ALT_NAMES
    openssl req "${ec[@]}" -keyout "$1.key" -out "$1.csr" -subj "/CN=delaylab $1" 2>/dev/null
    printf 'basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=%s\nsubjectAltName=%s\n' \
        "$2" "$3" > "$1.ext"
    openssl x509 -req -in "$1.csr" -CA ca.pem -CAkey "$ca_dir/ca.key" -CAserial "$ca_dir/ca.srl" -CAcreateserial -days 365 \
        -extfile "$1.ext" -out "$1.pem" 2>/dev/null
    rm -f "$1.csr" "$1.ext"
}
sign router serverAuth "$san"
sign client clientAuth "DNS:delaylab-client"
chmod 600 ./*.key
echo "wrote $(pwd)/{ca,router,client}.{pem,key}"
