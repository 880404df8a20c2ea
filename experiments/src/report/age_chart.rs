//! `goal-age.png`: the distribution of the goal's age when acted on, as cumulative curves,
//! one panel per pacing, one curve per setting (colour: the imagination's slowdown; solid:
//! asynchronous, dotted: synchronous).

use std::path::Path;

use anyhow::Context;
use coi_runtime::draw;
use image::{Rgb, RgbImage};

const PANEL_W: u32 = 420;
const PANEL_H: u32 = 260;
const LEFT: u32 = 40;
const TOP: u32 = 24;
const BOTTOM: u32 = 28;
const LEGEND_H: u32 = 60;
const COLORS: [[u8; 3]; 3] = [[46, 139, 87], [65, 105, 225], [178, 34, 34]];

/// One curve: its panel, its colour index, whether dotted, and the histogram it draws.
pub(super) struct Curve {
    pub panel: usize,
    pub color: usize,
    pub dotted: bool,
    pub counts: Vec<u64>,
}

/// Draws `curves` into panels named `panels`, each panel's x axis up to the age by which all
/// its curves reached 99.5%, with `legend` (colour index → label) beneath.
pub(super) fn chart(
    panels: &[&str],
    curves: &[Curve],
    legend: &[String],
    path: &Path,
) -> anyhow::Result<()> {
    let mut img = RgbImage::from_pixel(
        PANEL_W * panels.len() as u32,
        PANEL_H + LEGEND_H,
        Rgb([255, 255, 255]),
    );
    let black = Rgb([0, 0, 0]);
    let (plot_w, plot_h) = (PANEL_W - LEFT - 16, PANEL_H - TOP - BOTTOM);
    for (pi, name) in panels.iter().enumerate() {
        let x0 = pi as u32 * PANEL_W + LEFT;
        draw::text(&mut img, x0, 6, name, black, 48);
        draw::fill(&mut img, x0, TOP, 1, plot_h, black);
        draw::fill(&mut img, x0, TOP + plot_h, plot_w, 1, black);
        draw::text(&mut img, x0 - 32, TOP, "1.0", black, 3);
        draw::text(&mut img, x0 - 8, TOP + plot_h + 4, "0", black, 3);
        let mine: Vec<&Curve> = curves.iter().filter(|c| c.panel == pi).collect();
        let max_age = axis(&mine);
        let label = format!("{max_age} frames old");
        draw::text(
            &mut img,
            x0 + plot_w - 8 * label.len() as u32,
            TOP + plot_h + 12,
            &label,
            black,
            24,
        );
        for curve in mine {
            let total: u64 = curve.counts.iter().sum();
            if total == 0 {
                continue;
            }
            let [r, g, b] = COLORS[curve.color % COLORS.len()];
            let (mut below, mut next_age) = (0u64, 0usize);
            let mut last_y = TOP + plot_h;
            for px in 0..plot_w {
                // Every age up to this pixel's right edge, each counted once.
                let upto = ((px as usize + 1) * max_age).div_ceil(plot_w as usize);
                while next_age < upto {
                    below += curve.counts.get(next_age).copied().unwrap_or(0);
                    next_age += 1;
                }
                let share = (below as f64 / total as f64).min(1.0);
                let y = TOP + plot_h - (share * plot_h as f64) as u32;
                if curve.dotted && px % 4 >= 2 {
                    last_y = y;
                    continue;
                }
                // A vertical run joins the steps of the curve.
                let (from, to) = (y.min(last_y), y.max(last_y));
                draw::fill(&mut img, x0 + px, from, 2, to - from + 2, Rgb([r, g, b]));
                last_y = y;
            }
        }
    }
    for (i, label) in legend.iter().enumerate() {
        let [r, g, b] = COLORS[i % COLORS.len()];
        let y = PANEL_H + 6 + i as u32 * 14;
        draw::fill(&mut img, LEFT, y + 3, 20, 3, Rgb([r, g, b]));
        draw::text(&mut img, LEFT + 28, y, label, black, 60);
    }
    let note = "solid: asynchronous, dotted: synchronous; y: share of actions";
    draw::text(&mut img, LEFT + 300, PANEL_H + 6, note, black, 70);
    img.save(path)
        .with_context(|| format!("writing {}", path.display()))
}

/// The age by which every curve reached 99.5% of its actions, in tens, at least 20 frames.
fn axis(curves: &[&Curve]) -> usize {
    let reach = |c: &Curve| {
        let total: u64 = c.counts.iter().sum();
        let mut below = 0;
        c.counts
            .iter()
            .position(|n| {
                below += n;
                below as f64 >= 0.995 * total as f64
            })
            .unwrap_or(c.counts.len())
    };
    let age = curves.iter().map(|c| reach(c)).max().unwrap_or(0);
    (age + 1).div_ceil(10).max(2) * 10
}
