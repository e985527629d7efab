//! The survey manifest: a CSV file with one row per galaxy.
//!
//! ```text
//! # comment lines start with '#'; blank lines are ignored
//! id,path,z,pa,ref_x,ref_y,re
//! 7991-12701,cubes/manga-7991-12701-LOGCUBE.fits.gz,0.0282,,,,
//! 8140-12703,cubes/manga-8140-12703-LOGCUBE.fits.gz,,45,37,37,14.5
//! ```
//!
//! The first line that is not a comment is the header; it names the columns, in any order.
//! Columns (`id` and `path` are required, the others optional; an empty cell means the default):
//!
//! | column  | unit            | meaning (default)                                                              |
//! |---------|-----------------|--------------------------------------------------------------------------------|
//! | `id`    |                 | the galaxy's name and output directory `OUT/ID/`: 1–64 of `A-Z a-z 0-9 . _ -`, not starting with `.`; unique |
//! | `path`  |                 | the cube; a relative path is relative to the manifest's directory              |
//! | `z`     | dimensionless   | redshift for the line mask (default: from the file, else measured, as `velmap map`) |
//! | `pa`    | degrees E of N  | position angle of the major axis (default: from the white-light image)         |
//! | `ref_x`, `ref_y` | spaxels (zero-based) | reference spaxel, both or neither (default: highest S/N near the centre) |
//! | `re`    | spaxels         | effective radius for the rotation-curve summary (default: the half-light radius of the white-light image within the footprint) |
//!
//! A cell may be quoted (`"..."`, with `""` for a quote) to hold a comma.

use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// One galaxy of the manifest.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Galaxy {
    /// Name and output sub-directory.
    pub id: String,
    /// The cube (absolute, or relative to the working directory when the manifest was read).
    pub path: PathBuf,
    /// Redshift for the line mask.
    pub z: Option<f64>,
    /// Position angle of the major axis, degrees east of north.
    pub pa_deg: Option<f64>,
    /// Reference spaxel (x, y), zero-based.
    pub reference: Option<(usize, usize)>,
    /// Effective radius, spaxels.
    pub re_spaxels: Option<f64>,
}

/// The columns a manifest may have.
pub const COLUMNS: &[&str] = &["id", "path", "z", "pa", "ref_x", "ref_y", "re"];

/// Split one CSV line into cells (RFC 4180 quoting, no line breaks inside a cell).
fn split_csv(line: &str) -> std::result::Result<Vec<String>, String> {
    let mut cells = Vec::new();
    let mut cur = String::new();
    let mut chars = line.chars().peekable();
    let mut quoted = false;
    let mut was_quoted = false;
    while let Some(c) = chars.next() {
        if quoted {
            if c == '"' {
                if chars.peek() == Some(&'"') {
                    cur.push('"');
                    chars.next();
                } else {
                    quoted = false;
                }
            } else {
                cur.push(c);
            }
        } else if c == '"' && cur.trim().is_empty() && !was_quoted {
            cur.clear();
            quoted = true;
            was_quoted = true;
        } else if c == ',' {
            cells.push(if was_quoted {
                std::mem::take(&mut cur)
            } else {
                std::mem::take(&mut cur).trim().to_string()
            });
            was_quoted = false;
        } else if was_quoted {
            if !c.is_whitespace() {
                return Err("has text after a closing quote".into());
            }
        } else {
            cur.push(c);
        }
    }
    if quoted {
        return Err("has an unclosed quote".into());
    }
    cells.push(if was_quoted {
        cur
    } else {
        cur.trim().to_string()
    });
    Ok(cells)
}

/// Whether `id` can name an output directory.
pub fn valid_id(id: &str) -> bool {
    !id.is_empty()
        && id.len() <= 64
        && !id.starts_with('.')
        && id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'))
}

/// Read a manifest file.
pub fn read(path: &Path) -> Result<Vec<Galaxy>> {
    let bytes = std::fs::read(path).map_err(|e| Error::input(path, format!("cannot read: {e}")))?;
    let text = String::from_utf8(bytes)
        .map_err(|_| Error::input(path, "is not a UTF-8 text (CSV) file"))?;
    let base = path.parent().unwrap_or(Path::new(""));
    parse(&text, base).map_err(|msg| Error::input(path, msg))
}

/// Parse manifest text; relative cube paths are joined to `base`.
pub fn parse(text: &str, base: &Path) -> std::result::Result<Vec<Galaxy>, String> {
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim_end_matches('\r')))
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'));
    let Some((hline, header)) = lines.next() else {
        return Err("has no header line (id,path,...)".into());
    };
    let names = split_csv(header).map_err(|e| format!("line {hline} {e}"))?;
    let mut col = std::collections::HashMap::new();
    for (k, n) in names.iter().enumerate() {
        let n = n.to_ascii_lowercase();
        if !COLUMNS.contains(&n.as_str()) {
            return Err(format!(
                "line {hline}: unknown column '{n}' (the columns are {})",
                COLUMNS.join(", ")
            ));
        }
        if col.insert(n.clone(), k).is_some() {
            return Err(format!("line {hline}: column '{n}' appears twice"));
        }
    }
    for req in ["id", "path"] {
        if !col.contains_key(req) {
            return Err(format!("line {hline}: the header has no '{req}' column"));
        }
    }
    let mut out: Vec<Galaxy> = Vec::new();
    let mut seen = std::collections::HashSet::new();
    for (ln, line) in lines {
        let cells = split_csv(line).map_err(|e| format!("line {ln} {e}"))?;
        if cells.len() != names.len() {
            return Err(format!(
                "line {ln} has {} cells, the header {}",
                cells.len(),
                names.len()
            ));
        }
        let cell = |name: &str| -> Option<&str> {
            col.get(name)
                .map(|&k| cells[k].as_str())
                .filter(|s| !s.is_empty())
        };
        let num = |name: &str,
                   lo: f64,
                   hi: f64,
                   unit: &str|
         -> std::result::Result<Option<f64>, String> {
            match cell(name) {
                None => Ok(None),
                Some(s) => match s.parse::<f64>() {
                    Ok(v) if v.is_finite() && v > lo && v < hi => Ok(Some(v)),
                    _ => Err(format!(
                        "line {ln}: {name} '{s}' is not a number in ({lo}, {hi}){unit}"
                    )),
                },
            }
        };
        let id = cell("id").ok_or_else(|| format!("line {ln} has an empty id"))?;
        if !valid_id(id) {
            return Err(format!(
                "line {ln}: id '{id}' must be 1-64 characters of A-Z a-z 0-9 . _ - not starting with '.'"
            ));
        }
        if !seen.insert(id.to_string()) {
            return Err(format!("line {ln}: id '{id}' appears twice"));
        }
        let p = cell("path").ok_or_else(|| format!("line {ln} ({id}) has an empty path"))?;
        let p = PathBuf::from(p);
        let path = if p.is_absolute() { p } else { base.join(p) };
        let z = num("z", -0.01, 10.0, "")?;
        let pa_deg = num("pa", -360.0, 360.0, " degrees")?;
        let re_spaxels = num("re", 0.0, 1e4, " spaxels")?;
        let int = |name: &str| -> std::result::Result<Option<usize>, String> {
            cell(name)
                .map(|s| {
                    s.parse::<usize>().map_err(|_| {
                        format!("line {ln}: {name} '{s}' is not a zero-based spaxel index")
                    })
                })
                .transpose()
        };
        let reference = match (int("ref_x")?, int("ref_y")?) {
            (Some(x), Some(y)) => Some((x, y)),
            (None, None) => None,
            _ => return Err(format!("line {ln}: give both ref_x and ref_y, or neither")),
        };
        out.push(Galaxy {
            id: id.to_string(),
            path,
            z,
            pa_deg,
            reference,
            re_spaxels,
        });
    }
    if out.is_empty() {
        return Err("lists no galaxy".into());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_columns_in_any_order_with_quotes_and_defaults() {
        let text = "# a sample\npath,id,z,re\n\"a,b.fits\",g1,0.03,\n/abs/c.fits, g2 ,,12.5\n";
        let g = parse(text, Path::new("/data")).unwrap();
        assert_eq!(g.len(), 2);
        assert_eq!(g[0].path, PathBuf::from("/data/a,b.fits"));
        assert_eq!(g[0].z, Some(0.03));
        assert_eq!(g[0].re_spaxels, None);
        assert_eq!(g[1].id, "g2");
        assert_eq!(g[1].path, PathBuf::from("/abs/c.fits"));
        assert_eq!(g[1].re_spaxels, Some(12.5));
    }

    #[test]
    fn refuses_bad_rows_with_the_line_number() {
        let bad = [
            ("id,path\n", "lists no galaxy"),
            ("id,path,colour\ng,c.fits,red\n", "unknown column 'colour'"),
            (
                "id,path\ng,c.fits\ng,d.fits\n",
                "line 3: id 'g' appears twice",
            ),
            ("id,path\n../g,c.fits\n", "line 2: id '../g'"),
            ("id,path,z\ng,c.fits,nan\n", "line 2: z 'nan'"),
            ("id,path,ref_x\ng,c.fits,3\n", "both ref_x and ref_y"),
            ("id,path\ng,c.fits,extra\n", "line 2 has 3 cells"),
            ("path\nc.fits\n", "no 'id' column"),
            ("id,path\ng,\"c.fits\n", "unclosed quote"),
        ];
        for (text, want) in bad {
            let e = parse(text, Path::new("")).unwrap_err();
            assert!(e.contains(want), "{text:?}: got '{e}', want '{want}'");
        }
    }
}
