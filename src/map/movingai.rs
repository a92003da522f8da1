//! MovingAI `.map` reading and writing and `.scen` reading (DESIGN section 2).
//!
//! `.map`: `type octile`, `height H`, `width W`, `map`, then H rows of W characters.
//! Passable `.` `G` `S`; blocked `@` `O` `T` `W`. Text after the H rows is ignored.
//! `.scen`: `version 1`, then rows: bucket, map, width, height, start x, start y, goal x,
//! goal y, optimal length (tab or space separated).

use super::grid::{Grid, Pos, MAX_SIDE};
use super::MapError;
use std::path::Path;

fn parse_err(file: &str, line: usize, col: usize, msg: impl Into<String>) -> MapError {
    MapError::Parse { file: file.to_string(), line, col, msg: msg.into() }
}

/// Decode file bytes as UTF-8 text, naming the line and column of the first bad byte.
pub(super) fn decode<'a>(file: &str, bytes: &'a [u8]) -> Result<&'a str, MapError> {
    if let Some(off) = bytes.iter().position(|b| *b == 0) {
        let (line, col) = line_col(bytes, off);
        return Err(parse_err(file, line, col, "binary data (NUL byte): not a text map file"));
    }
    std::str::from_utf8(bytes).map_err(|e| {
        let (line, col) = line_col(bytes, e.valid_up_to());
        parse_err(file, line, col, "not UTF-8 text: not a map file")
    })
}

fn line_col(bytes: &[u8], offset: usize) -> (usize, usize) {
    let before = &bytes[..offset];
    let line = before.iter().filter(|b| **b == b'\n').count() + 1;
    let col = offset - before.iter().rposition(|b| *b == b'\n').map_or(0, |p| p + 1) + 1;
    (line, col)
}

/// Parse a header line `key value`, requiring `key`.
fn header_value<'a>(file: &str, lines: &[&'a str], idx: usize, key: &str) -> Result<&'a str, MapError> {
    let Some(raw) = lines.get(idx) else {
        return Err(parse_err(file, idx + 1, 1, format!("missing header line `{key} ...` (file ends early)")));
    };
    let mut it = raw.split_whitespace();
    match it.next() {
        Some(k) if k == key => {}
        Some(k) => return Err(parse_err(file, idx + 1, 1, format!("expected header `{key}`, found `{k}`"))),
        None => return Err(parse_err(file, idx + 1, 1, format!("expected header `{key}`, found an empty line"))),
    }
    let Some(v) = it.next() else {
        return Err(parse_err(file, idx + 1, key.len() + 1, format!("header `{key}` has no value")));
    };
    if it.next().is_some() {
        return Err(parse_err(file, idx + 1, 1, format!("header `{key}` has extra text after its value")));
    }
    Ok(v)
}

fn dimension(file: &str, line: usize, key: &str, v: &str) -> Result<usize, MapError> {
    let n: usize = v.parse().map_err(|_| parse_err(file, line, key.len() + 2, format!("{key} `{v}` is not a positive integer")))?;
    if n == 0 {
        return Err(parse_err(file, line, key.len() + 2, format!("{key} is 0")));
    }
    if n > MAX_SIDE {
        return Err(parse_err(file, line, key.len() + 2, format!("{key} {n} is above the maximum of {MAX_SIDE}")));
    }
    Ok(n)
}

/// Parse `.map` text; `file` names the source in error messages.
pub fn parse_map(file: &str, bytes: &[u8]) -> Result<Grid, MapError> {
    let text = decode(file, bytes)?;
    if text.trim().is_empty() {
        return Err(parse_err(file, 1, 1, "empty file: expected a MovingAI map (`type octile`)"));
    }
    let lines: Vec<&str> = text.lines().map(|l| l.strip_suffix('\r').unwrap_or(l)).collect();
    let ty = header_value(file, &lines, 0, "type")?;
    if ty != "octile" {
        return Err(parse_err(file, 1, 6, format!("map type `{ty}` is not supported (expected `octile`)")));
    }
    // MovingAI writes height then width; accept either order.
    let (mut height, mut width) = (None, None);
    for idx in 1..=2 {
        let raw = lines.get(idx).copied().unwrap_or("");
        let key = raw.split_whitespace().next().unwrap_or("");
        match key {
            "height" if height.is_none() => height = Some(dimension(file, idx + 1, "height", header_value(file, &lines, idx, "height")?)?),
            "width" if width.is_none() => width = Some(dimension(file, idx + 1, "width", header_value(file, &lines, idx, "width")?)?),
            _ => {
                let want = if height.is_none() { "height" } else { "width" };
                header_value(file, &lines, idx, want)?;
            }
        }
    }
    let (height, width) = (height.unwrap(), width.unwrap());
    header_value(file, &lines, 3, "map").or_else(|e| {
        // `map` has no value: accept exactly `map`
        if lines.get(3).map(|l| l.trim()) == Some("map") {
            Ok("")
        } else {
            Err(e)
        }
    })?;
    let mut blocked = Vec::with_capacity(width * height);
    for r in 0..height {
        let line_no = 5 + r;
        let Some(row) = lines.get(4 + r) else {
            return Err(parse_err(file, line_no, 1, format!("the map has {r} rows but the header says height {height}")));
        };
        let mut n = 0;
        for (c, ch) in row.chars().enumerate() {
            if c >= width {
                return Err(parse_err(file, line_no, c + 1, format!("row is longer than the header's width {width}")));
            }
            let b = match ch {
                '.' | 'G' | 'S' => false,
                '@' | 'O' | 'T' | 'W' => true,
                other => {
                    return Err(parse_err(
                        file,
                        line_no,
                        c + 1,
                        format!("unknown map character {other:?} (passable: . G S; blocked: @ O T W)"),
                    ))
                }
            };
            blocked.push(b);
            n += 1;
        }
        if n < width {
            return Err(parse_err(file, line_no, n + 1, format!("row has {n} cells but the header says width {width}")));
        }
    }
    Ok(Grid::from_blocked(width, height, blocked))
}

/// Read a `.map` file.
pub fn read_map(path: &Path) -> Result<Grid, MapError> {
    let file = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| MapError::Io { file: file.clone(), error: e })?;
    parse_map(&file, &bytes)
}

/// `.map` text for a grid (`.` free, `@` blocked).
pub fn map_to_string(grid: &Grid) -> String {
    let mut s = format!("type octile\nheight {}\nwidth {}\nmap\n", grid.height(), grid.width());
    for y in 0..grid.height() {
        for x in 0..grid.width() {
            s.push(if grid.is_blocked(Pos::new(x as u32, y as u32)) { '@' } else { '.' });
        }
        s.push('\n');
    }
    s
}

/// Write a `.map` file atomically (temp file + rename).
pub fn write_map(path: &Path, grid: &Grid) -> Result<(), MapError> {
    write_atomic(path, map_to_string(grid).as_bytes())
}

/// Write bytes to `path` through a temporary file in the same folder and a rename, so a
/// reader never sees a half-written file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), MapError> {
    let file = path.display().to_string();
    let io = |e| MapError::Io { file: file.clone(), error: e };
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(format!(".{}.tmp", std::process::id()));
    let tmp = std::path::PathBuf::from(tmp);
    std::fs::write(&tmp, bytes).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        io(e)
    })
}

/// One scenario query.
#[derive(Clone, Debug, PartialEq)]
pub struct ScenRow {
    pub bucket: u32,
    /// The map path as written in the file.
    pub map: String,
    pub width: usize,
    pub height: usize,
    pub start: Pos,
    pub goal: Pos,
    /// Optimal 8-connected, no-corner-cutting length as recorded in the file.
    pub optimal: f64,
}

/// Parse `.scen` text.
pub fn parse_scen(file: &str, bytes: &[u8]) -> Result<Vec<ScenRow>, MapError> {
    let text = decode(file, bytes)?;
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, l)) if l.trim().starts_with("version") => {}
        Some(_) => return Err(parse_err(file, 1, 1, "expected `version 1` as the first line of a scenario file")),
        None => return Err(parse_err(file, 1, 1, "empty file: expected a MovingAI scenario (`version 1`)")),
    }
    let mut rows = Vec::new();
    for (i, raw) in lines {
        let line = raw.strip_suffix('\r').unwrap_or(raw);
        if line.trim().is_empty() {
            continue;
        }
        let line_no = i + 1;
        // fields are tab separated; the map path never contains tabs. Fall back to whitespace.
        let fields: Vec<&str> =
            if line.contains('\t') { line.split('\t').map(str::trim).collect() } else { line.split_whitespace().collect() };
        if fields.len() != 9 {
            return Err(parse_err(file, line_no, 1, format!("expected 9 fields, found {}", fields.len())));
        }
        let col_of = |k: usize| -> usize {
            // 1-based column where field k starts
            let mut pos = 0;
            let mut rest = line;
            for f in fields.iter().take(k) {
                let at = rest.find(f).unwrap_or(0) + f.len();
                pos += at;
                rest = &rest[at..];
            }
            pos + rest.find(fields[k]).unwrap_or(0) + 1
        };
        let int = |k: usize, what: &str| -> Result<u32, MapError> {
            fields[k]
                .parse::<u32>()
                .map_err(|_| parse_err(file, line_no, col_of(k), format!("{what} `{}` is not a non-negative integer", fields[k])))
        };
        let optimal: f64 = fields[8]
            .parse()
            .ok()
            .filter(|v: &f64| v.is_finite() && *v >= 0.0)
            .ok_or_else(|| parse_err(file, line_no, col_of(8), format!("optimal length `{}` is not a number >= 0", fields[8])))?;
        rows.push(ScenRow {
            bucket: int(0, "bucket")?,
            map: fields[1].to_string(),
            width: int(2, "width")? as usize,
            height: int(3, "height")? as usize,
            start: Pos::new(int(4, "start x")?, int(5, "start y")?),
            goal: Pos::new(int(6, "goal x")?, int(7, "goal y")?),
            optimal,
        });
    }
    Ok(rows)
}

/// Read a `.scen` file.
pub fn read_scen(path: &Path) -> Result<Vec<ScenRow>, MapError> {
    let file = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| MapError::Io { file: file.clone(), error: e })?;
    parse_scen(&file, &bytes)
}

/// `.scen` text for rows.
pub fn scen_to_string(rows: &[ScenRow]) -> String {
    let mut s = String::from("version 1\n");
    for r in rows {
        s.push_str(&format!(
            "{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{:.8}\n",
            r.bucket, r.map, r.width, r.height, r.start.x, r.start.y, r.goal.x, r.goal.y, r.optimal
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &[u8]) -> String {
        parse_map("t.map", text).unwrap_err().to_string()
    }

    #[test]
    fn reads_and_writes_a_map() {
        let text = "type octile\nheight 2\nwidth 3\nmap\n.@T\nGS.\ncitation text here\n";
        let g = parse_map("t.map", text.as_bytes()).unwrap();
        assert_eq!((g.width(), g.height()), (3, 2));
        assert!(g.is_blocked(Pos::new(1, 0)) && g.is_blocked(Pos::new(2, 0)));
        assert!(g.is_free(Pos::new(0, 1)) && g.is_free(Pos::new(1, 1)));
        let back = parse_map("t.map", map_to_string(&g).as_bytes()).unwrap();
        assert_eq!(back, g);
    }

    #[test]
    fn errors_name_file_line_and_column() {
        assert_eq!(err(b""), "t.map:1:1: empty file: expected a MovingAI map (`type octile`)");
        assert!(err(b"height 2\n").starts_with("t.map:1:1: expected header `type`"));
        assert!(err(b"type octile\nheight 2\nwidth 2\nmap\n..\n.x\n").starts_with("t.map:6:2: unknown map character 'x'"));
        assert!(err(b"type octile\nheight 2\nwidth 2\nmap\n...\n..\n").starts_with("t.map:5:3: row is longer"));
        assert!(err(b"type octile\nheight 2\nwidth 2\nmap\n..\n.\n").starts_with("t.map:6:2: row has 1 cells"));
        assert!(err(b"type octile\nheight 3\nwidth 2\nmap\n..\n..\n").starts_with("t.map:7:1: the map has 2 rows"));
        assert!(err(b"type octile\nheight 9999\nwidth 2\nmap\n").contains("above the maximum of 4096"));
        assert!(err(b"type octile\nheight x\nwidth 2\nmap\n").contains("height `x` is not a positive integer"));
        assert!(err(b"type octile\nheight 2\nwidth 2\nmap\n\xff\xfe\n").starts_with("t.map:5:1: not UTF-8"));
        assert!(err(b"\x00\x01\x02binary").contains("binary data"));
        assert!(err(b"type octile\nheight 2\nheight 2\nmap\n").contains("expected header `width`"));
    }

    #[test]
    fn reads_a_scenario() {
        let text = "version 1\n0\tmaps/a.map\t49\t49\t1\t11\t1\t12\t1\n3\tb.map\t10\t10\t0\t0\t9\t9\t12.72792206\n";
        let rows = parse_scen("t.scen", text.as_bytes()).unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0].start, Pos::new(1, 11));
        assert_eq!(rows[1].goal, Pos::new(9, 9));
        assert!((rows[1].optimal - 12.72792206).abs() < 1e-12);
        let e = parse_scen("t.scen", b"version 1\n0\ta\t1\t1\t-1\t0\t0\t0\t0\n").unwrap_err().to_string();
        assert!(e.starts_with("t.scen:2:") && e.contains("start x `-1`"), "{e}");
    }
}
