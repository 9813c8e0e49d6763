//! Point lists: `--points` syntax (`K`, `A..B`, `A..=B`, comma-separated) both ways.

/// The points of a `--points` list (`K`, `A..B`, `A..=B`, comma-separated) of an experiment
/// with `n` points: sorted, each once. Refuses empty ranges, points out of range, bad syntax.
pub fn parse_points(spec: &str, n: usize) -> Result<Vec<usize>, String> {
    let bad = |part: &str, why: &str| format!("--points `{spec}`: `{part}` {why}");
    let num = |part: &str, t: &str| {
        t.trim()
            .parse::<usize>()
            .map_err(|_| bad(part, "is not a point number, `A..B` or `A..=B`"))
    };
    let mut out = Vec::new();
    for part in spec.split(',') {
        let part = part.trim();
        if part.is_empty() {
            return Err(bad(part, "is empty (a stray comma?)"));
        }
        let (lo, hi) = if let Some((a, b)) = part.split_once("..=") {
            (num(part, a)?, num(part, b)?)
        } else if let Some((a, b)) = part.split_once("..") {
            let b = num(part, b)?;
            if b == 0 {
                return Err(bad(part, "is an empty range"));
            }
            (num(part, a)?, b - 1)
        } else {
            let k = num(part, part)?;
            (k, k)
        };
        if lo > hi {
            return Err(bad(part, "is an empty range"));
        }
        if hi >= n {
            return Err(bad(part, &format!("reaches point {hi}, out of range")));
        }
        out.extend(lo..=hi);
    }
    out.sort_unstable();
    out.dedup();
    Ok(out)
}

/// A sorted point list in `--points` syntax: contiguous runs as `A..=B`.
pub fn points_spec(points: &[usize]) -> String {
    let mut parts = Vec::new();
    let mut i = 0;
    while i < points.len() {
        let mut j = i;
        while j + 1 < points.len() && points[j + 1] == points[j] + 1 {
            j += 1;
        }
        parts.push(if j == i {
            points[i].to_string()
        } else {
            format!("{}..={}", points[i], points[j])
        });
        i = j + 1;
    }
    parts.join(",")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn point_lists_round_trip_through_the_spec() {
        for pts in [vec![0], vec![0, 1, 2, 3], vec![1, 3, 4, 5, 9], vec![2, 7]] {
            let spec = points_spec(&pts);
            assert_eq!(parse_points(&spec, 10).unwrap(), pts, "{spec}");
        }
        assert_eq!(points_spec(&[1, 3, 4, 5, 9]), "1,3..=5,9");
    }
}
