//! `sim-bridge log report`: one self-contained HTML file of a recorded flight, as Flight
//! Review is for PX4's logs: the log's summary and the paper's panels, each an inline SVG
//! (no script, no network, nothing beside the file).

use crate::logtool::{panel_svg, FlightPanel};

/// The page: `title`, the summary (the `log stats` text) and every panel.
pub fn report_html(title: &str, summary: &str, panels: &[FlightPanel]) -> Result<String, String> {
    let mut html = String::with_capacity(1 << 20);
    html.push_str("<!doctype html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n");
    html.push_str("<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n");
    html.push_str(&format!("<title>{}</title>\n", escape(title)));
    html.push_str(STYLE);
    html.push_str("</head>\n<body>\n");
    html.push_str(&format!("<h1>{}</h1>\n", escape(title)));
    html.push_str(&format!(
        "<details open><summary>The log</summary><pre data-field=\"summary\">{}</pre></details>\n",
        escape(summary)
    ));
    html.push_str("<main>\n");
    for p in panels {
        let drawn = p.lines.iter().any(|l| !l.2.is_empty());
        html.push_str(&format!(
            "<figure data-panel=\"{}\" data-drawn=\"{drawn}\">\n",
            escape(p.name)
        ));
        html.push_str(&panel_svg(p)?);
        html.push_str(&format!(
            "\n<figcaption>{}</figcaption>\n</figure>\n",
            escape(p.name)
        ));
    }
    html.push_str("</main>\n</body>\n</html>\n");
    Ok(html)
}

const STYLE: &str = "<style>
  body { font: 14px system-ui, sans-serif; margin: 12px; color: #222; }
  h1 { font-size: 18px; }
  pre { font-size: 12px; background: #f5f5f5; padding: 8px; overflow: auto; max-height: 24em; }
  main { display: grid; grid-template-columns: repeat(auto-fill, minmax(480px, 1fr)); gap: 10px; }
  figure { margin: 0; border: 1px solid #ddd; border-radius: 6px; padding: 4px; }
  figure svg { width: 100%; height: auto; }
  figcaption { font-size: 12px; color: #555; }
</style>
";

/// `s` as HTML text (also inside an attribute's quotes).
fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            _ => out.push(c),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use plotters::style::{BLUE, RED};

    #[test]
    fn every_panel_is_an_inline_svg_and_the_text_is_escaped() {
        let panels = [
            FlightPanel {
                name: "x [m]",
                x_desc: "t [s]",
                lines: vec![
                    ("actual", BLUE, vec![(0.0, 0.0), (1.0, 1.0)]),
                    ("ref", RED, vec![]),
                ],
            },
            FlightPanel {
                name: "y [m]",
                x_desc: "t [s]",
                lines: vec![("actual", BLUE, vec![])],
            },
        ];
        let html = report_html("a <b> & \"c\"", "stats <here>", &panels).unwrap();
        assert_eq!(html.matches("<figure ").count(), 2);
        assert_eq!(html.matches("<svg").count(), 2);
        assert!(html.contains("<figure data-panel=\"x [m]\" data-drawn=\"true\">"));
        assert!(html.contains("<figure data-panel=\"y [m]\" data-drawn=\"false\">"));
        assert!(html.contains("<title>a &lt;b&gt; &amp; &quot;c&quot;</title>"));
        assert!(html.contains("stats &lt;here&gt;"));
        // Nothing fetched: no script, no stylesheet or image from elsewhere.
        assert!(!html.contains("<script") && !html.contains("<link") && !html.contains(" src="));
    }
}
