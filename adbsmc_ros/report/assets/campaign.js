
const CAMP = JSON.parse(document.getElementById('campaign').textContent);
function showRun(i){
  const r = CAMP.rows[i]; if (!r) return;
  const cmd = CAMP.rerun.replace('{controller}', r.controller).replace('{scenario}', r.scenario).replace('{seed}', r.seed);
  document.getElementById('run-detail').innerHTML = '<b>run ' + i + '</b>: ' + r.controller + ' on ' + r.scenario + ', seed ' + r.seed
    + ' — plant ' + JSON.stringify(r.uncertainty) + '; RMSE settled ' + (r.settled_rmse === null ? '∞' : r.settled_rmse.toExponential(3))
    + (r.failed ? ' (failed)' : '') + '<br>re-run with its report page: <code>' + cmd + '</code> · <a href="#run-' + i + '">its row</a>';
  document.querySelectorAll('tr.runrow').forEach(e => e.style.background = '');
  const row = document.getElementById('run-' + i); if (row) row.style.background = '#ffd';
  const tr = CAMP.traces[String(i)];
  const d = document.getElementById('fig-run');
  if (tr) Plotly.react(d, [{type: 'scatter', mode: 'lines', x: tr.t, y: tr.e, name: 'max |e|, joints 1–2'}],
    {height: 320, margin: {l: 70, r: 20, t: 20, b: 40}, xaxis: {title: {text: 't [s]'}}, yaxis: {title: {text: '|e| [rad]'}, type: 'log', exponentformat: 'power'}});
  else Plotly.purge(d);
  window.__selected_run = i;
}
(async () => {
  while (!(window.__report && window.__report.ready)) { if (window.__report && window.__report.error) return; await new Promise(r => setTimeout(r, 50)); }
  document.querySelectorAll('div.box').forEach(d => d.on('plotly_click', ev => { const p = ev.points[0]; if (p && p.customdata !== undefined) showRun(p.customdata); }));
  document.querySelectorAll('tr.runrow').forEach(e => e.addEventListener('click', () => showRun(Number(e.dataset.run))));
  const h = location.hash.match(/^#run-(\d+)$/); if (h) showRun(Number(h[1]));
})();
