#!/usr/bin/env bash
# Makes an SROS2-style DDS Security keystore for the pqm suite with OpenSSL:
# one CA (identity and permissions, as `ros2 security create_keystore`), the
# signed domain governance, and one enclave per node (its own key, its
# certificate signed by the CA, its signed permissions). Idempotent: the CA
# and existing enclaves are kept; new enclaves are added.
set -euo pipefail

usage() {
  cat <<'EOF'
usage: scripts/make_keystore.sh KEYSTORE [ENCLAVE...]

Creates (or extends) KEYSTORE:
  KEYSTORE/private/ca.key.pem, public/ca.cert.pem   the test CA (keep private/ secret)
  KEYSTORE/enclaves/governance.p7s                  signed domain governance
  KEYSTORE/enclaves/<ENCLAVE>/{identity_ca.cert.pem,cert.pem,key.pem,
      permissions_ca.cert.pem,governance.p7s,permissions.p7s}

ENCLAVE is an absolute name such as /fetch_sim (ENCLAVE:read-only: see below); a node uses the enclave of
its fully qualified name unless `--ros-args --enclave NAME` says otherwise.
Without ENCLAVE: the suite's nodes (/fetch_sim /pqm_node /aimer_push
/aimer_reach /aimer_pick_and_place /trainer_node) and the clients
(/pqm_goal /pqm_echo).

Governance: unauthenticated participants not allowed, join access control
on, discovery, liveliness and whole RTPS messages encrypted, every topic
with read and write access control and its submessages encrypted (which
encrypts the data they carry); DDS domains 0-232. Not the separate payload
protection (data_protection_kind NONE): with it RustDDS 0.15.1 peers fail
to decode each other's samples (docs/SECURITY.md).

Each enclave may publish and subscribe every topic (`*`) on those domains;
ENCLAVE:read-only may subscribe to every topic but publish only what every
node must (rosout, diagnostics, parameter events and service replies,
discovery info).

Use it: ROS_SECURITY_ENABLE=true ROS_SECURITY_STRATEGY=Enforce \
        ROS_SECURITY_KEYSTORE=KEYSTORE launch_scripts/suite.sh ...
(docs/SECURITY.md).
EOF
}

[[ $# -ge 1 && $1 != -h && $1 != --help ]] || { usage; [[ $# -ge 1 ]] && exit 0 || exit 2; }
command -v openssl >/dev/null || { echo "make_keystore.sh: openssl is needed (Debian: apt-get install openssl)" >&2; exit 1; }
ks=$1; shift
enclaves=("$@")
[[ ${#enclaves[@]} -gt 0 ]] || enclaves=(/fetch_sim /pqm_node /aimer_push /aimer_reach /aimer_pick_and_place /trainer_node /pqm_goal /pqm_echo)

mkdir -p "$ks/private" "$ks/public" "$ks/enclaves"
chmod 700 "$ks/private"
ca_key=$ks/private/ca.key.pem
ca_cert=$ks/public/ca.cert.pem
if [[ ! -f $ca_key || ! -f $ca_cert ]]; then
  openssl ecparam -name prime256v1 -genkey -noout -out "$ca_key" 2>/dev/null
  openssl req -x509 -new -key "$ca_key" -out "$ca_cert" -days 3650 -sha256 \
    -subj "/CN=pqm_keystore_ca" 2>/dev/null
  echo "make_keystore.sh: new CA in $ks"
fi

now=$(date -u -d '-1 day' +%Y-%m-%dT%H:%M:%S)
until=$(date -u -d '+10 years' +%Y-%m-%dT%H:%M:%S)

gov=$ks/enclaves/governance.p7s
if [[ ! -f $gov ]]; then
  cat >"$ks/enclaves/governance.xml" <<'EOF'
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains>
        <id_range><min>0</min><max>232</max></id_range>
      </domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>ENCRYPT</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
          <data_protection_kind>NONE</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
EOF
  openssl smime -sign -in "$ks/enclaves/governance.xml" -text -out "$gov" \
    -signer "$ca_cert" -inkey "$ca_key"
fi

for spec in "${enclaves[@]}"; do
  enclave=${spec%:read-only}
  publish='<topic>*</topic>'
  if [[ $spec == *:read-only ]]; then
    publish='<topic>rt/rosout</topic><topic>rt/diagnostics</topic><topic>rt/parameter_events</topic><topic>rr/*</topic><topic>ros_discovery_info</topic>'
  fi
  [[ $enclave == /* ]] || { echo "make_keystore.sh: enclave \`$enclave\` must start with /" >&2; exit 2; }
  dir=$ks/enclaves${enclave}
  if [[ -f $dir/permissions.p7s && -f $dir/cert.pem && -f $dir/key.pem ]]; then
    continue
  fi
  mkdir -p "$dir"
  # The subject names the enclave (SROS2: CN=<enclave>); '/' escaped for -subj.
  subj="/CN=${enclave//\//\\/}"
  openssl ecparam -name prime256v1 -genkey -noout -out "$dir/key.pem.tmp" 2>/dev/null
  openssl pkcs8 -topk8 -nocrypt -in "$dir/key.pem.tmp" -out "$dir/key.pem"
  rm -f "$dir/key.pem.tmp"
  chmod 600 "$dir/key.pem"
  openssl req -new -key "$dir/key.pem" -out "$dir/req.pem" -subj "$subj" 2>/dev/null
  serial=$(od -An -N8 -tu8 /dev/urandom | tr -d ' ')
  openssl x509 -req -in "$dir/req.pem" -CA "$ca_cert" -CAkey "$ca_key" -days 3650 -sha256 \
    -set_serial "$serial" -out "$dir/cert.pem" 2>/dev/null
  rm -f "$dir/req.pem"
  cp "$ca_cert" "$dir/identity_ca.cert.pem"
  cp "$ca_cert" "$dir/permissions_ca.cert.pem"
  cp "$gov" "$dir/governance.p7s"
  cat >"$dir/permissions.xml" <<EOF
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="${enclave}">
      <subject_name>CN=${enclave}</subject_name>
      <validity>
        <not_before>${now}</not_before>
        <not_after>${until}</not_after>
      </validity>
      <allow_rule>
        <domains>
          <id_range><min>0</min><max>232</max></id_range>
        </domains>
        <publish><topics>${publish}</topics></publish>
        <subscribe><topics><topic>*</topic></topics></subscribe>
      </allow_rule>
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
EOF
  openssl smime -sign -in "$dir/permissions.xml" -text -out "$dir/permissions.p7s" \
    -signer "$ca_cert" -inkey "$ca_key"
  echo "make_keystore.sh: enclave $enclave"
done
