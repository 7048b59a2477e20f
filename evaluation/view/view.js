/* refm view: the group selector and the player (window.refmPlayer) on the embedded or served data. */
(function () {
  'use strict';
  const status = document.getElementById('status');
  const fail = (err) => {
    status.textContent = 'error: ' + (err && err.message ? err.message : String(err));
    console.error(err);
  };
  window.addEventListener('error', (e) => fail(e.error || e.message));
  const data = JSON.parse(document.getElementById('refm-data').textContent);
  document.getElementById('title').textContent = data.title;
  const el = (id) => document.getElementById(id);
  const player = new RefmPlayer({
    canvas: el('view'), captions: el('captions'), play: el('play'), scrub: el('scrub'), counter: el('counter'),
    speed: el('speed'), loop: el('loop'), follow: el('follow'), plot: el('pen-plot'),
    plotMetric: el('plot-metric'),
  }, { highlight: true, metrics: true, plot: true });
  window.refmPlayer = player;
  const select = el('group');
  data.groups.forEach((g, i) => select.add(new Option(g.label, String(i))));
  select.hidden = data.groups.length < 2;

  async function load(i) {
    const group = data.groups[i];
    if (!group.panels) {
      const answer = await fetch(group.url);
      if (!answer.ok) throw new Error(`${group.url}: ${answer.status} ${await answer.text()}`);
      group.panels = (await answer.json()).panels;
    }
    document.body.dataset.ready = '';
    await player.show(group.panels);
    document.body.dataset.ready = '1';
  }

  select.addEventListener('change', () => load(Number(select.value)).catch(fail));
  load(0).catch(fail);
})();
