//! Where a store lives, as `--db` (or `DATABASE_URL`) names it: a SQLite
//! file path, or a PostgreSQL URL (`postgres://user@host:port/db`).
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

/// A store's location.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Location {
    /// A SQLite file (created with its folder when missing).
    Sqlite(PathBuf),
    /// A PostgreSQL connection URL; the database must exist.
    Postgres(String),
}

impl Location {
    /// The location as shown to people and hashed into cluster job names:
    /// the path, or the URL without its password.
    pub fn display_name(&self) -> String {
        match self {
            Location::Sqlite(p) => p.display().to_string(),
            Location::Postgres(url) => without_password(url),
        }
    }
}

/// The URL without its password, in the authority (`user:secret@`) or in
/// the query (`?password=…`, `sslpassword=…`); a URL that does not parse is
/// not shown at all.
fn without_password(url: &str) -> String {
    let Ok(mut u) = url::Url::parse(url) else {
        return "postgres://(a URL that does not parse)".into();
    };
    let _ = u.set_password(None);
    if u.query_pairs()
        .any(|(k, _)| k == "password" || k == "sslpassword")
    {
        let kept: Vec<(String, String)> = u
            .query_pairs()
            .filter(|(k, _)| k != "password" && k != "sslpassword")
            .map(|(k, v)| (k.into_owned(), v.into_owned()))
            .collect();
        if kept.is_empty() {
            u.set_query(None);
        } else {
            u.query_pairs_mut().clear().extend_pairs(kept);
        }
    }
    u.to_string()
}

impl FromStr for Location {
    type Err = String;

    fn from_str(s: &str) -> Result<Location, String> {
        if s.is_empty() {
            return Err("empty database location (hint: a SQLite file such as db/xfer.sqlite, or postgres://user@host:5432/db)".into());
        }
        if s.starts_with("postgres://") || s.starts_with("postgresql://") {
            return Ok(Location::Postgres(s.to_owned()));
        }
        if let Some(path) = s
            .strip_prefix("sqlite://")
            .or_else(|| s.strip_prefix("sqlite:"))
        {
            return Ok(Location::Sqlite(PathBuf::from(
                path.split('?').next().unwrap_or(path),
            )));
        }
        if let Some((scheme, _)) = s.split_once("://") {
            return Err(format!(
                "unsupported database URL scheme `{scheme}://` (hint: use a SQLite file path, sqlite://PATH, or postgres://user@host:port/db)"
            ));
        }
        Ok(Location::Sqlite(PathBuf::from(s)))
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.display_name())
    }
}

impl From<&Path> for Location {
    fn from(p: &Path) -> Location {
        Location::Sqlite(p.to_owned())
    }
}

impl From<PathBuf> for Location {
    fn from(p: PathBuf) -> Location {
        Location::Sqlite(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_paths_and_urls() {
        assert_eq!(
            "db/x.sqlite".parse(),
            Ok(Location::Sqlite("db/x.sqlite".into()))
        );
        assert_eq!(
            "sqlite://db/x.sqlite?mode=rwc".parse(),
            Ok(Location::Sqlite("db/x.sqlite".into()))
        );
        assert_eq!(
            "postgres://me@h:5433/x".parse(),
            Ok(Location::Postgres("postgres://me@h:5433/x".into()))
        );
        assert!("mysql://me@h/x"
            .parse::<Location>()
            .unwrap_err()
            .contains("unsupported"));
        assert!("".parse::<Location>().is_err());
    }

    #[test]
    fn hides_the_password() {
        assert_eq!(
            without_password("postgres://me:s3cr:et@h:5433/x?sslmode=disable"),
            "postgres://me@h:5433/x?sslmode=disable"
        );
        assert_eq!(without_password("postgres://h/x"), "postgres://h/x");
        assert_eq!(without_password("postgresql://me@h"), "postgresql://me@h");
        assert_eq!(
            without_password("postgres://me:hun/ter2@h/x"),
            "postgres://(a URL that does not parse)"
        );
        assert_eq!(
            without_password("postgres://me@h/x?password=secret&sslmode=require"),
            "postgres://me@h/x?sslmode=require"
        );
        assert_eq!(
            without_password("postgres://me@h/x?password=secret"),
            "postgres://me@h/x"
        );
        assert_eq!(
            without_password("postgres://me@h/x?host=%2Ftmp%2Fpg&sslpassword=k"),
            "postgres://me@h/x?host=%2Ftmp%2Fpg"
        );
        assert_eq!(
            without_password("postgres://me@localhost/x?host=/tmp/pg"),
            "postgres://me@localhost/x?host=/tmp/pg"
        );
    }
}
