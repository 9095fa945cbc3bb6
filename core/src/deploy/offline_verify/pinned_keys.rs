//! The keys a robot trusts: read from a JWKS or an SPKI PEM, each with its key id (the RFC 7638
//! thumbprint where the JWKS names none).

use base64::engine::general_purpose::URL_SAFE_NO_PAD;
use base64::Engine;
use ed25519_dalek::pkcs8::DecodePublicKey;
use ed25519_dalek::VerifyingKey;
use sha2::{Digest, Sha256};

/// A public key the robot trusts, with its key id (the RFC 7638 thumbprint).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PinnedKey {
    pub kid: String,
    pub key: VerifyingKey,
}

/// RFC 7638 JWK thumbprint: base64url SHA-256 of the required members in lexicographic order.
pub fn thumbprint(key: &VerifyingKey) -> String {
    let x = URL_SAFE_NO_PAD.encode(key.to_bytes());
    let canonical = format!(r#"{{"crv":"Ed25519","kty":"OKP","x":"{x}"}}"#);
    URL_SAFE_NO_PAD.encode(Sha256::digest(canonical.as_bytes()))
}

/// Reads the pinned keys of a JWKS document (`{"keys": [{"kty":"OKP","crv":"Ed25519","x":..,"kid":..}]}`).
pub fn keys_from_jwks(text: &str) -> Result<Vec<PinnedKey>, String> {
    let jwks: serde_json::Value =
        serde_json::from_str(text).map_err(|e| format!("the JWKS is not JSON: {e}"))?;
    let keys = jwks["keys"].as_array().ok_or("the JWKS has no \"keys\" array")?;
    keys.iter()
        .enumerate()
        .map(|(i, k)| {
            if k["kty"] != "OKP" || k["crv"] != "Ed25519" {
                return Err(format!("keys[{i}]: not an OKP Ed25519 key"));
            }
            let x = k["x"].as_str().ok_or(format!("keys[{i}]: no \"x\""))?;
            let bytes: [u8; 32] = URL_SAFE_NO_PAD
                .decode(x)
                .ok()
                .and_then(|b| b.try_into().ok())
                .ok_or(format!("keys[{i}].x: not 32 base64url bytes"))?;
            let key = VerifyingKey::from_bytes(&bytes).map_err(|e| format!("keys[{i}].x: {e}"))?;
            let kid = match k["kid"].as_str() {
                Some(kid) => kid.to_string(),
                None => thumbprint(&key),
            };
            Ok(PinnedKey { kid, key })
        })
        .collect()
}

/// Reads one pinned key from an SPKI PEM (`-----BEGIN PUBLIC KEY-----`); its kid is its thumbprint.
pub fn key_from_pem(text: &str) -> Result<PinnedKey, String> {
    let key = VerifyingKey::from_public_key_pem(text.trim())
        .map_err(|e| format!("not an Ed25519 SubjectPublicKeyInfo PEM: {e}"))?;
    Ok(PinnedKey { kid: thumbprint(&key), key })
}
