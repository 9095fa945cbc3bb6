#!/usr/bin/env python3
"""Verifies a pdc-gains table with PyJWT + cryptography, sharing no code with the signer.

Usage: verify_jws.py BASE_URL TABLE_ID

Fetches the JWKS and the table (as JSON and as application/jose), verifies the compact JWS with
the key named by its `kid`, checks that the payload is byte for byte the served `table`, and that
a one-byte change to the payload or to the signature makes verification fail. Exit 0 when all hold.
"""
import base64
import json
import sys
import urllib.request

import jwt  # PyJWT
from jwt.exceptions import InvalidSignatureError, DecodeError


def get(url, accept="application/json"):
    req = urllib.request.Request(url, headers={"Accept": accept})
    with urllib.request.urlopen(req, timeout=30) as resp:
        return resp.headers.get("Content-Type", ""), resp.read()


def b64url_decode(s):
    return base64.urlsafe_b64decode(s + "=" * (-len(s) % 4))


def b64url_encode(b):
    return base64.urlsafe_b64encode(b).rstrip(b"=").decode()


def verify(token, keys):
    header = jwt.get_unverified_header(token)
    assert header["alg"] in ("EdDSA", "Ed25519"), header
    key = keys[header["kid"]]
    return jwt.api_jws.PyJWS().decode_complete(token, key=key, algorithms=["EdDSA"])["payload"]


def must_fail(token, keys, what):
    try:
        verify(token, keys)
    except (InvalidSignatureError, DecodeError, ValueError):
        return
    raise AssertionError(f"a one-byte change to the {what} still verified")


def main(base, table_id):
    _, jwks_bytes = get(f"{base}/.well-known/jwks.json")
    jwks = json.loads(jwks_bytes)
    keys = {}
    for jwk in jwks["keys"]:
        assert jwk["kty"] == "OKP" and jwk["crv"] == "Ed25519", jwk
        assert "d" not in jwk, "a private key is served"
        keys[jwk["kid"]] = jwt.PyJWK(jwk, algorithm="EdDSA").key

    ctype, token = get(f"{base}/v1/gain-tables/{table_id}", accept="application/jose")
    assert ctype.startswith("application/jose"), ctype
    token = token.decode()
    payload = verify(token, keys)

    _, doc_bytes = get(f"{base}/v1/gain-tables/{table_id}")
    doc = json.loads(doc_bytes)
    assert doc["jws"] == token
    text = doc_bytes.decode()
    raw_table = text[text.index('"table":') + len('"table":'): text.rindex(',"jws":')]
    assert raw_table.encode() == payload, "the served table is not the signed payload"
    assert json.loads(payload)["id"] == table_id

    head, body, sig = token.split(".")
    altered = bytearray(b64url_decode(body))
    altered[len(altered) // 2] ^= 0x01
    must_fail(f"{head}.{b64url_encode(bytes(altered))}.{sig}", keys, "payload")
    altered_sig = bytearray(b64url_decode(sig))
    altered_sig[0] ^= 0x01
    must_fail(f"{head}.{body}.{b64url_encode(bytes(altered_sig))}", keys, "signature")
    print(f"verified {table_id} with kid {jwt.get_unverified_header(token)['kid']}")


if __name__ == "__main__":
    main(sys.argv[1].rstrip("/"), sys.argv[2])
