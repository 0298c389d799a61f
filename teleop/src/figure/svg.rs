//! What plotters' SVG lacks: the displayed size on the root element, polylines without
//! repeated points (a zero-length segment renders as a spur with miter joins) and with
//! round joins.

use std::fmt::Write as _;

/// Post-processes plotters' output: sets the displayed size on the root
/// element (the `viewBox` keeps the canvas size), drops repeated consecutive
/// points of polylines (zero-length segments render as spurs with miter
/// joins) and gives polylines round joins.
pub(super) fn polish(svg: &str, width: u32, height: u32) -> String {
    let mut out = String::with_capacity(svg.len());
    let mut rest = svg;
    let root = rest.find("<svg ").and_then(|i| rest[i..].find(" viewBox=").map(|j| (i, i + j)));
    if let Some((i, k)) = root {
        out.push_str(&rest[..i]);
        let _ = write!(out, "<svg width=\"{width}\" height=\"{height}\"");
        rest = &rest[k..];
    }
    while let Some(i) = rest.find("<polyline ") {
        let (head, tail) = rest.split_at(i + "<polyline ".len());
        out.push_str(head);
        out.push_str("stroke-linejoin=\"round\" ");
        rest = tail;
        let Some(p) = rest.find("points=\"") else { break };
        let Some(q) = rest[p + 8..].find('"') else { break };
        out.push_str(&rest[..p + 8]);
        let mut last = "";
        let mut first = true;
        for pt in rest[p + 8..p + 8 + q].split_whitespace() {
            if pt != last {
                if !first {
                    out.push(' ');
                }
                out.push_str(pt);
                last = pt;
                first = false;
            }
        }
        rest = &rest[p + 8 + q..];
    }
    out.push_str(rest);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_root_gets_its_size_and_polylines_lose_repeated_points() {
        let svg = "<?xml version=\"1.0\"?>\n<svg width=\"2000\" height=\"800\" viewBox=\"0 0 2000 800\">\n\
                   <polyline fill=\"none\" points=\"1,2 1,2 3,4 3,4 3,4 5,6 1,2\"/>\n<text>1,2 1,2</text>\n</svg>\n";
        let want = "<?xml version=\"1.0\"?>\n<svg width=\"1000\" height=\"400\" viewBox=\"0 0 2000 800\">\n\
                    <polyline stroke-linejoin=\"round\" fill=\"none\" points=\"1,2 3,4 5,6 1,2\"/>\n<text>1,2 1,2</text>\n</svg>\n";
        assert_eq!(polish(svg, 1000, 400), want);
    }
}
