"""``limu-damping report``: the page of a processed run (simulate -> process -> report).

A short static bag (60 s) and a short vehicle bag (120 s: 40 s at rest, a 12 s GPS outage, the
default 3 % GPS outliers) are simulated and processed once per module; each is reported once. The
checks: the page exists in both forms, names every metric ``evaluate`` produced, references only PNGs
that exist (and the ones the run must have), describes the run, refuses to overwrite, and reusing an
earlier evaluation gives the same page. The ANEES band is checked against a Monte Carlo.
"""
import html
import json
import re
from pathlib import Path

import numpy as np
import pytest

from limu_damping.offline.evaluate import NOT_METRICS
from limu_damping.offline.report import anees_band, metric_rows, targets, write_report

SIMS = {
    'static': ({'scenario': 'static', 'duration_s': 60.0, 'seed': 3}, {'calibration_s': 20.0}),
    'vehicle': ({'scenario': 'vehicle', 'duration_s': 120.0, 'seed': 4,
                 'vehicle_initial_stationary_s': 40.0, 'gps_outage_windows_s': [80.0, 12.0]},
                {'variants': False}),
}
IMG_MD = re.compile(r'!\[[^\]]*\]\(([^)]+)\)')
IMG_HTML = re.compile(r'<img src="([^"]+)"')


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    """Name -> (processed bag, report folder) for both scenarios."""
    from limu_damping.cli.commands.simulate import write_bag
    from limu_damping.offline.process import process_bag
    from limu_damping.params.simulator import SIMULATOR_SPECS
    from limu_damping.params.spec import resolve
    root = tmp_path_factory.mktemp('report')
    out = {}
    for name, (sim, kw) in SIMS.items():
        write_bag(resolve(SIMULATOR_SPECS, sim), root / f'{name}_sim', progress=False)
        process_bag(root / f'{name}_sim', root / f'{name}_proc', progress=False, **kw)
        write_report(root / f'{name}_proc', root / f'{name}_report')
        out[name] = (root / f'{name}_proc', root / f'{name}_report')
    return out


@pytest.mark.parametrize('name', sorted(SIMS))
@pytest.mark.slow
def test_page_names_every_metric_and_only_existing_pngs(runs, name):
    bag, rep = runs[name]
    md = (rep / 'report.md').read_text(encoding='utf-8')
    page_html = (rep / 'report.html').read_text(encoding='utf-8')
    metrics = json.loads((rep / 'metrics.json').read_text())
    for key in list(metrics) + list(metrics['not_available']):
        if key not in NOT_METRICS:
            assert key in md, key
            assert key in page_html, key
    refs_md, refs_html = IMG_MD.findall(md), IMG_HTML.findall(page_html)
    assert refs_md and sorted(refs_md) == sorted(refs_html)
    assert len(set(refs_md)) == len(refs_md)                 # each figure once
    for ref in refs_md:
        assert (rep / ref).is_file(), ref
    # every PNG the evaluation wrote is on the page
    assert sorted(p.name for p in rep.glob('*.png')) == sorted(refs_md)
    must = {'fig4_raw_vs_smoothed.png', 'fig5_true_drift.png', 'fig6_7_drift_error.png', 'allan.png',
            'angular_error.png'}
    if name == 'vehicle':
        must |= {'secondary_position_error.png', 'secondary_velocity_error.png',
                 'secondary_attitude_error.png', 'secondary_lambda.png', 'secondary_nees.png'}
    assert must <= set(refs_md)
    assert md.count('How to read this:') == len(refs_md)
    # the run's description
    sim = SIMS[name][0]
    assert f'Scenario {name}, {sim["duration_s"]:.4g} s simulated, seed {sim["seed"]}' in md
    assert '| primary | K_omega |' in md


@pytest.mark.slow
def test_targets_on_the_page(runs):
    _, rep = runs['vehicle']
    md = (rep / 'report.md').read_text(encoding='utf-8')
    metrics = json.loads((rep / 'metrics.json').read_text())
    assert metrics['secondary.epochs'] > 50
    lo, hi = anees_band(metrics['secondary.epochs'])
    row = next(line for line in md.splitlines() if line.startswith('| secondary.anees |'))
    assert f'{lo:.2f} … {hi:.2f}' in row
    verdict = 'PASS' if lo <= metrics['secondary.anees'] <= hi else 'FAIL'
    assert f'| {verdict} |' in row
    # primary targets are the static bench test's: not judged on a vehicle drive
    row = next(line for line in md.splitlines()
               if line.startswith('| primary.angular_error_reduction |'))
    assert '| not judged |' in row
    # flagged GPS outliers are counted on the page (3 % of ~80 fixes: some are flagged)
    assert metrics['secondary.gps_flagged'] >= 1
    assert f'{metrics["secondary.gps_flagged"]} GPS updates flagged as outliers' in md


@pytest.mark.slow
def test_refuses_to_overwrite(runs, capsys):
    from limu_damping.cli.main import main
    bag, rep = runs['static']
    before = (rep / 'report.md').read_bytes()
    from limu_damping.io.bag import OutputRefusedError
    with pytest.raises(OutputRefusedError, match='--overwrite'):
        write_report(bag, rep)
    assert main(['report', str(bag), '--out', str(rep)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and 'exists' in err and 'not overwriting' in err
    assert (rep / 'report.md').read_bytes() == before
    # --overwrite never removes a bag
    with pytest.raises(ValueError, match='holds a bag'):
        write_report(bag, bag, overwrite=True)
    assert (bag / 'metadata.yaml').is_file()


@pytest.mark.slow
def test_reusing_an_evaluation_gives_the_same_page(runs, tmp_path):
    """--metrics/--plots (an earlier `evaluate`) and evaluating here give the same page."""
    from limu_damping.cli.main import main
    bag, rep = runs['vehicle']
    out = tmp_path / 'again'
    assert main(['report', str(bag), '--out', str(out), '--metrics', str(rep / 'metrics.json'),
                 '--plots', str(rep)]) == 0
    assert (out / 'report.md').read_text() == (rep / 'report.md').read_text()
    assert sorted(p.name for p in out.glob('*.png')) == sorted(p.name for p in rep.glob('*.png'))
    # and it may replace its own output with --overwrite, with a new title
    assert main(['report', str(bag), '--out', str(out), '--metrics', str(rep / 'metrics.json'),
                 '--plots', str(rep), '--overwrite', '--title', 'Second look']) == 0
    assert (out / 'report.md').read_text().startswith('# Second look\n')
    # re-rendering in place: the reused evaluation lives inside the folder being replaced
    pngs = sorted(p.name for p in out.glob('*.png'))
    assert main(['report', str(bag), '--out', str(out), '--metrics', str(out / 'metrics.json'),
                 '--plots', str(out), '--overwrite']) == 0
    assert sorted(p.name for p in out.glob('*.png')) == pngs
    assert (out / 'report.md').read_text() == (rep / 'report.md').read_text()


@pytest.mark.slow
def test_bad_input_is_one_clear_error(tmp_path, runs):
    with pytest.raises(FileNotFoundError, match='not a bag folder'):
        write_report(tmp_path, tmp_path / 'r')
    with pytest.raises(ValueError, match='--plots needs --metrics'):
        write_report(runs['static'][0], tmp_path / 'r', plots_dir=tmp_path)
    assert not (tmp_path / 'r').exists()


def test_anees_band_covers_95_percent_of_chi2_means():
    """Monte Carlo: the mean of K independent chi2(15) falls inside the band 95 % of the time."""
    rng = np.random.default_rng(7)
    for k in (1, 40, 500):
        lo, hi = anees_band(k)
        assert lo < 15.0 < hi
        means = rng.chisquare(15, size=(20000, k)).mean(axis=1)
        inside = np.mean((means >= lo) & (means <= hi))
        assert abs(inside - 0.95) < 0.006, (k, inside)       # binomial sd 0.0015
    assert anees_band(4000)[1] - anees_band(4000)[0] < anees_band(40)[1] - anees_band(40)[0]


def test_targets_and_rows_on_synthetic_metrics():
    m = {'primary.angular_error_reduction': 10.0, 'primary.drift_error_over_bound': 1.6,
         'primary.allan_quantization_ratio': float('nan'), 'primary.allan_arw_ratio': 1.09,
         'secondary.anees': 15.0, 'secondary.epochs': 100,
         'primary.drift_error_deg_per_h': {'60s': [0.1, -0.2, 0.3]},
         'secondary.attitude_rms_deg': [0.01, 0.02, 0.3], 'bag': '/x'}
    verdicts = {t.metric: t.verdict for t in targets(m, 'static')}
    assert verdicts == {'primary.angular_error_reduction': 'PASS',
                        'primary.drift_error_over_bound': 'FAIL',
                        'primary.allan_quantization_ratio': 'not measured',
                        'primary.allan_arw_ratio': 'PASS', 'secondary.anees': 'PASS'}
    assert {t.metric: t.verdict for t in targets(m, 'turntable')}[
        'primary.angular_error_reduction'] == 'not judged'
    m['secondary.anees'] = 17.0                              # far outside the 100-epoch band
    assert {t.metric: t.verdict for t in targets(m)}['secondary.anees'] == 'FAIL'
    rows = {r[0]: r for r in metric_rows(m)}
    assert 'bag' not in rows
    assert rows['primary.drift_error_deg_per_h[60s]'][1:3] == ('x 0.1, y -0.2, z 0.3', 'deg/h')
    assert rows['secondary.attitude_rms_deg'][1] == 'roll 0.01, pitch 0.02, heading 0.3'
    assert rows['primary.allan_quantization_ratio'][1] == 'n/a'


@pytest.mark.slow
def test_captions_say_when_the_open_loop_variant_is_missing(runs):
    """The vehicle bag was processed with variants=False: Figs. 6/7's right panel is not open loop."""
    notes = {}
    for name in SIMS:
        md = (runs[name][1] / 'report.md').read_text(encoding='utf-8')
        notes[name] = 'it is not an open-loop run' in md
    assert notes == {'static': False, 'vehicle': True}


def test_a_metric_that_cannot_be_computed_is_na_with_its_reason_never_zero():
    """not_available (evaluate's list) gives n/a rows with the reason, the target notes it, and a
    missing count in a sentence is n/a, not 0."""
    from limu_damping.offline.report import build_report
    m = {'primary.allan_quantization_ratio': 80.0,
         'secondary.horizontal_rms_m': 1.2, 'secondary.outputs': 10,
         'reference': {'source': 'file ref.csv', 'samples': 100, 'velocity': True,
                       'attitude': False},
         'not_available': {'primary.allan_arw_ratio': 'the Allan fit found no angle-random-walk '
                                                      'term in the smoothed gyro z curve',
                           'secondary.gps_flagged': 'only `limu-damping process` writes ...'}}
    md = build_report(m, {}, {}, ['secondary_position_error.png']).to_markdown()
    assert '| primary.allan_arw_ratio | n/a | 0.9 … 1.1 | not measured | the Allan fit found' in md
    assert '## Not available' in md
    assert '| primary.allan_arw_ratio | the Allan fit found no angle-random-walk term' in md
    assert 'n/a GPS updates flagged as outliers' in md and ' 0 GPS updates' not in md
    assert 'Navigation compared with: file ref.csv (position, velocity; 100 samples)' in md
    assert 'primary.allan_arw_ratio | 0 |' not in md


def _chromium() -> str | None:
    import os
    import shutil
    names = (os.environ.get('LIMU_CHROMIUM', ''), 'chromium', 'chromium-browser', 'google-chrome')
    return next((p for p in map(shutil.which, filter(None, names)) if p), None)


#: Appended to a copy of the page: once everything has loaded, what the browser made of it (each
#: image's decoded size and laid-out width, the tables, the page height) goes into the DOM, which
#: ``--dump-dom`` prints.
_PROBE = """<script>
window.addEventListener('load', function () {
  var r = {images: Array.prototype.map.call(document.images, function (i) {
             return {src: i.getAttribute('src'), complete: i.complete, width: i.naturalWidth,
                     height: i.naturalHeight, shown: i.getBoundingClientRect().width}; }),
           tables: document.querySelectorAll('table').length,
           headings: Array.prototype.map.call(document.querySelectorAll('h2'),
                                              function (h) { return h.textContent; }),
           title: document.title, height: document.body.scrollHeight};
  var pre = document.createElement('pre'); pre.id = 'limu-probe';
  pre.textContent = JSON.stringify(r); document.body.appendChild(pre);
});
</script>"""


def _render_in_chromium(chromium: str, folder: Path, page: str, extra_html: str = '') -> dict:
    """Serve ``folder`` on loopback, load ``page`` (with the probe) in headless Chromium and return
    the probe's findings."""
    import functools
    import http.server
    import subprocess
    import tempfile
    import threading
    html_text = (folder / page).read_text(encoding='utf-8')
    probed = html_text.replace('</body></html>', extra_html + _PROBE + '</body></html>')
    assert probed != html_text
    (folder / 'probe.html').write_text(probed, encoding='utf-8')
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(folder))
    handler.log_message = lambda *a, **k: None
    server = http.server.ThreadingHTTPServer(('127.0.0.1', 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        with tempfile.TemporaryDirectory() as profile:
            # flags of /work/.library/env/machines/python.md: no sandbox as root, no background
            # network (closed network here), a fresh profile
            proc = subprocess.run(
                [chromium, '--headless', '--no-sandbox', '--disable-gpu', '--disable-quic',
                 '--no-first-run', '--disable-background-networking', '--disable-component-update',
                 '--disable-sync', f'--user-data-dir={profile}', '--window-size=1200,900',
                 '--virtual-time-budget=20000', '--dump-dom',
                 f'http://127.0.0.1:{server.server_address[1]}/probe.html'],
                capture_output=True, text=True, timeout=120)
    finally:
        server.shutdown()
        server.server_close()
        (folder / 'probe.html').unlink()
    found = re.search(r'<pre id="limu-probe">(.*?)</pre>', proc.stdout, re.S)
    assert found, f'no probe output (exit {proc.returncode}): {proc.stderr[-500:]}'
    return json.loads(html.unescape(found.group(1)))


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()[:24]
    assert data[:8] == b'\x89PNG\r\n\x1a\n'
    return int.from_bytes(data[16:20], 'big'), int.from_bytes(data[20:24], 'big')


@pytest.mark.slow
def test_report_page_renders_in_a_real_browser_with_every_image(runs):
    """report.html in headless Chromium (Debian's package; .ci/run installs it): the page lays out,
    every figure is fetched and decoded at the PNG's own size and shown; a missing image is caught
    by the same probe (so the check can fail)."""
    chromium = _chromium()
    if chromium is None:
        pytest.skip('Chromium not found (apt-get install chromium; .ci/run installs it; or set '
                    'LIMU_CHROMIUM=/path/to/chromium)')
    _, rep = runs['vehicle']
    got = _render_in_chromium(chromium, rep, 'report.html',
                              extra_html='<img src="no_such_figure.png" alt="control">')
    assert got['title'] == 'limu_damping evaluation: vehicle run'
    assert got['tables'] >= 4 and got['height'] > 3000
    assert {'Run', 'Targets', 'All metrics', 'Secondary level (SINS/GPS filter)'} <= set(
        got['headings'])
    figures = [i for i in got['images'] if i['src'] != 'no_such_figure.png']
    refs = IMG_HTML.findall((rep / 'report.html').read_text(encoding='utf-8'))
    assert [i['src'] for i in figures] == refs and len(refs) >= 10
    for img in figures:
        assert img['complete'] and (img['width'], img['height']) == _png_size(rep / img['src']), img
        assert img['shown'] > 300, img                      # laid out, scaled to the page
    control = next(i for i in got['images'] if i['src'] == 'no_such_figure.png')
    assert control['width'] == 0                            # a broken image is seen as broken
