
const FIGS = JSON.parse(document.getElementById('figs').textContent);
const EVENTS = JSON.parse(document.getElementById('events').textContent);
function b64bytes(b64){const s=atob(b64);const a=new Uint8Array(s.length);for(let i=0;i<s.length;i++)a[i]=s.charCodeAt(i);return a;}
async function loadPlotly(){
  if (!('DecompressionStream' in window)) throw new Error('this browser has no DecompressionStream (needs Chrome/Edge 80+, Firefox 113+, Safari 16.4+)');
  const gz = b64bytes(document.getElementById('plotly-gz').textContent.trim());
  const stream = new Blob([gz]).stream().pipeThrough(new DecompressionStream('gzip'));
  const src = await new Response(stream).text();
  const s = document.createElement('script'); s.text = src; document.head.appendChild(s);
}
let syncing = false;
function linkAxes(divs){
  for (const d of divs){
    d.on('plotly_relayout', ev => {
      if (syncing) return;
      let r = null;
      if ('xaxis.range[0]' in ev) r = [ev['xaxis.range[0]'], ev['xaxis.range[1]']];
      else if ('xaxis.range' in ev) r = ev['xaxis.range'];
      else if ('xaxis.autorange' in ev) r = 'auto';
      if (r === null) return;
      syncing = true;
      const ps = divs.filter(o => o !== d).map(o => Plotly.relayout(o, r === 'auto' ? {'xaxis.autorange': true} : {'xaxis.range': r}));
      Promise.all(ps).finally(() => { syncing = false; });
    });
  }
}
function zoomAll(divs, range){
  syncing = true;
  const upd = range ? {'xaxis.range': range} : {'xaxis.autorange': true};
  Promise.all(divs.map(d => Plotly.relayout(d, upd))).finally(() => { syncing = false; });
}
async function main(){
  await loadPlotly();
  const divs = [];
  for (const f of FIGS){
    const d = document.getElementById(f.id);
    await Plotly.newPlot(d, f.data, f.layout, {responsive: true, displaylogo: false, scrollZoom: false});
    divs.push(d);
  }
  linkAxes(divs.filter(d => d.dataset.time === '1'));
  const z = document.getElementById('zoom');
  if (z){
    const td = divs.filter(d => d.dataset.time === '1');
    const add = (text, range) => { const b = document.createElement('button'); b.textContent = text; b.onclick = () => zoomAll(td, range); z.appendChild(b); };
    add('whole run', null);
    for (const e of EVENTS){ add(e.label + ': −20…+80 ms', [e.t - 0.02, e.t + 0.08]); add(e.label + ': −0.2…+1 s', [e.t - 0.2, e.t + 1.0]); }
  }
  window.__report = {ready: true, figures: divs.length};
  document.getElementById('status').textContent = '';
}
main().catch(err => { window.__report = {ready: false, error: String(err)}; document.getElementById('status').textContent = 'The plots could not be drawn: ' + err; console.error(err); });
