//! The session routing key: `x-rowguard-session`, the header (gRPC metadata) that carries
//! a request's session id where an L7 proxy can hash it (docs/DEPLOY.md). The id stays in
//! the body too; a request that names a session in both must name the same one.

use super::error::ServiceError;

/// The header, in gRPC metadata and on REST requests.
pub const SESSION_HEADER: &str = "x-rowguard-session";

/// The routing key a request carries, from the raw values of [`SESSION_HEADER`] (none,
/// or the one value; several, or one that is not visible ASCII, are refused), checked
/// against the session the request names elsewhere: `named` is that id and the field that
/// holds it, where the request names one.
pub fn checked<'a>(
    values: impl Iterator<Item = &'a [u8]>,
    named: Option<(&str, &str)>,
) -> Result<Option<&'a str>, ServiceError> {
    let key = routing_key(values)?;
    if let Some((field, id)) = named {
        agrees(key, id, field)?;
    }
    Ok(key)
}

fn routing_key<'a>(
    mut values: impl Iterator<Item = &'a [u8]>,
) -> Result<Option<&'a str>, ServiceError> {
    let Some(first) = values.next() else {
        return Ok(None);
    };
    if values.next().is_some() {
        return Err(ServiceError::InvalidArgument(format!(
            "{SESSION_HEADER}: given more than once"
        )));
    }
    match std::str::from_utf8(first) {
        Ok(s) if s.bytes().all(|b| b.is_ascii_graphic()) => Ok(Some(s)),
        _ => Err(ServiceError::InvalidArgument(format!(
            "{SESSION_HEADER}: not a session id (visible ASCII)"
        ))),
    }
}

/// Checks that the routing key, where one was sent, names the session `id` that the
/// request's `field` names.
pub fn agrees(key: Option<&str>, id: &str, field: &str) -> Result<(), ServiceError> {
    match key {
        Some(k) if k != id => Err(ServiceError::InvalidArgument(format!(
            "{SESSION_HEADER}: {:?} differs from {field} {:?}",
            clip(k),
            clip(id)
        ))),
        _ => Ok(()),
    }
}

/// The id a caller chose for a new session: the body's (empty is none), or else the
/// routing key's. Check the key against the body's id first ([`checked`] with
/// [`body_id`]).
pub fn chosen_id(key: Option<&str>, body: Option<&str>) -> Option<String> {
    body_id(body).or(key).map(str::to_string)
}

/// The id a creation's body names, for [`checked`]: none where it is empty.
pub fn body_id(body: Option<&str>) -> Option<&str> {
    body.filter(|b| !b.is_empty())
}

/// Whether `id` has the form of a session id: 128 bits as 32 lowercase hex digits, as
/// the service makes them and as a caller that chooses its own must.
pub fn is_session_id(id: &str) -> bool {
    id.len() == 32 && id.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f'))
}

/// At most 64 characters of a caller's string, for a message.
fn clip(s: &str) -> &str {
    s.char_indices().nth(64).map_or(s, |(i, _)| &s[..i])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_key_is_one_visible_ascii_value() {
        assert_eq!(routing_key(std::iter::empty()).unwrap(), None);
        assert_eq!(routing_key([&b"abc"[..]].into_iter()).unwrap(), Some("abc"));
        let two = routing_key([&b"a"[..], &b"b"[..]].into_iter()).unwrap_err();
        assert!(two.to_string().contains("more than once"), "{two}");
        assert!(routing_key([&b"a b"[..]].into_iter()).is_err());
        assert!(routing_key([&[0xff_u8][..]].into_iter()).is_err());
    }

    #[test]
    fn header_and_body_must_agree() {
        assert!(agrees(None, "x", "session_id").is_ok());
        assert!(agrees(Some("x"), "x", "session_id").is_ok());
        let e = agrees(Some("y"), "x", "session_id").unwrap_err();
        assert_eq!(e.code(), "invalid_argument");
        assert!(e.to_string().contains("differs from session_id"), "{e}");
        let long = "z".repeat(10_000);
        assert!(
            agrees(Some(&long), "x", "session_id")
                .unwrap_err()
                .to_string()
                .len()
                < 200
        );
    }

    #[test]
    fn a_chosen_id_comes_from_the_body_or_the_header() {
        assert_eq!(chosen_id(None, None), None);
        assert_eq!(chosen_id(None, Some("")), None);
        assert_eq!(chosen_id(Some("a"), None).as_deref(), Some("a"));
        assert_eq!(chosen_id(None, Some("b")).as_deref(), Some("b"));
        assert_eq!(chosen_id(Some("b"), Some("b")).as_deref(), Some("b"));
        let named = |body| body_id(body).map(|id| ("session_id", id));
        assert!(checked([&b"a"[..]].into_iter(), named(Some("b"))).is_err());
        assert!(checked([&b"a"[..]].into_iter(), named(Some(""))).is_ok());
    }

    #[test]
    fn session_ids_are_32_lowercase_hex_digits() {
        assert!(is_session_id(&format!("{:032x}", u128::MAX)));
        assert!(is_session_id(&"0".repeat(32)));
        assert!(!is_session_id(&"A".repeat(32)));
        assert!(!is_session_id(&"0".repeat(31)));
        assert!(!is_session_id("é"));
    }
}
