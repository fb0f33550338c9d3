//! A run's credentials: one `user:password` line in a file only its owner can read (0600).
//! The same file is the hub's Zenoh user/password dictionary, so the hub accepts exactly the
//! run's credentials and nothing else.
use crate::BridgeError;
use std::path::Path;

/// A user and a password for Zenoh's `usrpwd` authentication.
#[derive(Clone, PartialEq, Eq)]
pub struct Credentials {
    pub user: String,
    pub password: String,
}

impl std::fmt::Debug for Credentials {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Credentials {{ user: {:?}, password: <hidden> }}",
            self.user
        )
    }
}

impl Credentials {
    /// Parses the first non-empty line `user:password` (neither empty, the user without `:`).
    pub fn parse(text: &str, path: &str) -> Result<Self, BridgeError> {
        let bad = |reason: &str| BridgeError::Credentials {
            path: path.to_string(),
            reason: reason.to_string(),
        };
        let line = text
            .lines()
            .map(str::trim)
            .find(|l| !l.is_empty())
            .ok_or_else(|| bad("empty: expected one line `user:password`"))?;
        let (user, password) = line
            .split_once(':')
            .ok_or_else(|| bad("expected `user:password`"))?;
        if user.is_empty() || password.is_empty() {
            return Err(bad("user and password must both be non-empty"));
        }
        Ok(Self {
            user: user.to_string(),
            password: password.to_string(),
        })
    }

    /// Reads and parses `path`.
    pub fn load(path: &Path) -> Result<Self, BridgeError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| BridgeError::Credentials {
            path: p.clone(),
            reason: e.to_string(),
        })?;
        Self::parse(&text, &p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_first_line_and_refuses_bad_ones() {
        let c = Credentials::parse("\n u1:p:w \n", "f").expect("valid");
        assert_eq!(c.user, "u1");
        assert_eq!(c.password, "p:w");
        assert!(
            !format!("{c:?}").contains("p:w"),
            "the password is not logged"
        );
        for bad in ["", "nocolon", ":p", "u:"] {
            assert!(Credentials::parse(bad, "f").is_err(), "{bad:?}");
        }
    }
}
