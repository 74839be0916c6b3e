#!/bin/sh
# docker-compose.yml's redis: redis-server under the users of users.acl, their passwords
# taken from Docker secrets. Usage: start.sh [redis-server options...]
#
# Each password goes into the ACL file Redis loads as its SHA-256 (#<hex>), so no password
# is on a command line, in an environment variable, or in a file of the data volume.
# SECRETS_DIR, ACL_TEMPLATE and ACL_FILE default to where compose puts them (the test of
# these users runs this same script elsewhere).
set -eu
secrets=${SECRETS_DIR:-/run/secrets}
template=${ACL_TEMPLATE:-/usr/local/etc/redis/users.acl}
out=${ACL_FILE:-/data/users.acl}

hash_of() {
    # The password as motionsynth reads it (worker/secret_file.py): without trailing line breaks.
    if [ ! -s "$1" ]; then
        echo "start.sh: the secret $1 is missing or empty" >&2
        exit 2
    fi
    printf '%s' "$(sed 's/\r$//' "$1")" | sha256sum | cut -d' ' -f1
}

api=$(hash_of "$secrets/redis_api_password")
worker=$(hash_of "$secrets/redis_worker_password")
umask 077
sed -e '/^#/d' -e '/^$/d' \
    -e "s/@API_PASSWORD_HASH@/$api/" -e "s/@WORKER_PASSWORD_HASH@/$worker/" \
    "$template" > "$out"
if command -v docker-entrypoint.sh >/dev/null 2>&1; then
    # The official image's entrypoint: run as root, it gives /data (this file among it) to
    # the redis user and starts redis-server as that user.
    exec docker-entrypoint.sh redis-server "$@" --aclfile "$out"
fi
exec redis-server "$@" --aclfile "$out"
