//! [`Location`]: where the database is, as `--db` and `COGRAPH_DB` name it.

use std::path::{Path, PathBuf};

/// Where the database is: a SQLite file (the default), or a PostgreSQL
/// database named by a `postgres://` (or `postgresql://`) URL.
#[derive(Clone, PartialEq, Eq)]
pub enum Location {
    /// A SQLite database file, created when missing.
    File(PathBuf),
    /// A PostgreSQL connection URL (the database must exist).
    Postgres(String),
}

impl Location {
    /// The folder beside the database (a SQLite file's); None for
    /// PostgreSQL.
    pub fn folder(&self) -> Option<&Path> {
        match self {
            Self::File(path) => Some(path.parent().unwrap_or(Path::new("."))),
            Self::Postgres(_) => None,
        }
    }

    /// The folder that holds the maps besides `default` of the SQLite
    /// file `path`: `<its stem>.maps` beside it (`cograph.db`:
    /// `cograph.maps/`), one `<map>.db` each.
    pub fn maps_folder(path: &Path) -> PathBuf {
        let stem = path
            .file_stem()
            .map_or_else(|| "cograph".into(), |s| s.to_string_lossy().into_owned());
        path.with_file_name(format!("{stem}.maps"))
    }

    /// The SQLite file; None for PostgreSQL.
    pub fn file(&self) -> Option<&Path> {
        match self {
            Self::File(path) => Some(path),
            Self::Postgres(_) => None,
        }
    }
}

impl std::str::FromStr for Location {
    type Err = std::convert::Infallible;

    /// A `postgres://` or `postgresql://` URL names PostgreSQL; anything
    /// else is a file path.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let pg = ["postgres://", "postgresql://"].iter().any(|scheme| {
            s.len() >= scheme.len() && s[..scheme.len()].eq_ignore_ascii_case(scheme)
        });
        Ok(if pg {
            Self::Postgres(s.to_owned())
        } else {
            Self::File(PathBuf::from(s))
        })
    }
}

impl From<&Path> for Location {
    fn from(path: &Path) -> Self {
        Self::File(path.to_owned())
    }
}

impl From<&PathBuf> for Location {
    fn from(path: &PathBuf) -> Self {
        Self::File(path.clone())
    }
}

impl From<PathBuf> for Location {
    fn from(path: PathBuf) -> Self {
        Self::File(path)
    }
}

/// The file's path, or the URL with its password hidden (logs and errors
/// must not carry it).
impl std::fmt::Display for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::File(path) => write!(f, "{}", path.display()),
            Self::Postgres(url) => f.write_str(&without_password(url)),
        }
    }
}

impl std::fmt::Debug for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Location({self})")
    }
}

// `url` with the password in its user part (`user:password@`) as `***`.
fn without_password(url: &str) -> String {
    let Some(scheme_end) = url.find("://").map(|i| i + 3) else {
        return url.to_owned();
    };
    let rest = &url[scheme_end..];
    let authority_end = rest.find(['/', '?']).unwrap_or(rest.len());
    let Some(at) = rest[..authority_end].rfind('@') else {
        return url.to_owned();
    };
    match rest[..at].find(':') {
        Some(colon) => format!(
            "{}{}:***{}",
            &url[..scheme_end],
            &rest[..colon],
            &rest[at..]
        ),
        None => url.to_owned(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls_name_postgres_and_anything_else_a_file() {
        let pg: Location = "postgres://u:secret@db:5432/maps".parse().unwrap();
        assert_eq!(
            pg,
            Location::Postgres("postgres://u:secret@db:5432/maps".into())
        );
        assert!(matches!(
            "POSTGRESQL://db/maps".parse::<Location>().unwrap(),
            Location::Postgres(_)
        ));
        assert_eq!(
            "./cograph.db".parse::<Location>().unwrap(),
            Location::File("./cograph.db".into())
        );
        // A file whose name merely starts like a scheme stays a file.
        assert_eq!(
            "postgres.db".parse::<Location>().unwrap(),
            Location::File("postgres.db".into())
        );
        assert_eq!(pg.folder(), None);
        assert_eq!(
            Location::File("a/b.db".into()).folder(),
            Some(Path::new("a"))
        );
    }

    #[test]
    fn the_password_never_shows() {
        let shown = |s: &str| s.parse::<Location>().unwrap().to_string();
        assert_eq!(
            shown("postgres://u:secret@db:5432/maps?sslmode=require"),
            "postgres://u:***@db:5432/maps?sslmode=require"
        );
        assert_eq!(shown("postgres://u@db/maps"), "postgres://u@db/maps");
        assert_eq!(shown("postgres://db/maps"), "postgres://db/maps");
        assert!(
            !format!("{:?}", "postgres://u:pw@h/d".parse::<Location>().unwrap()).contains("pw")
        );
    }
}
