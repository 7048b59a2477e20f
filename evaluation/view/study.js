/* refm study: blind ranking of the results of each item per criterion; ratings export as CSV.
 * The page knows the items by id and the results by letter only; the key to the methods is a separate file. */
(function () {
  'use strict';
  const el = (id) => document.getElementById(id);
  const status = el('status');
  const say = (text, ok) => {
    status.textContent = text;
    status.className = ok ? 'ok' : '';
  };
  const fail = (err) => {
    say('error: ' + (err && err.message ? err.message : String(err)));
    console.error(err);
  };
  window.addEventListener('error', (e) => fail(e.error || e.message));
  const data = JSON.parse(el('refm-data').textContent);
  el('title').textContent = data.title;
  const player = new RefmPlayer({
    canvas: el('view'), captions: el('captions'), play: el('play'), scrub: el('scrub'), counter: el('counter'),
    speed: el('speed'), loop: el('loop'), follow: el('follow'),
  }, { highlight: false, metrics: false, plot: false });
  window.refmPlayer = player;
  const storeKey = 'refm-study:' + data.study_id;
  let ratings = {};
  try {
    ratings = JSON.parse(localStorage.getItem(storeKey) || '{}');
  } catch (e) {
    ratings = {};
  }
  el('rater').value = localStorage.getItem(storeKey + ':rater') || '';
  el('rater').addEventListener('change', () => localStorage.setItem(storeKey + ':rater', el('rater').value));
  let index = 0;

  const options = (item) => item.panels.slice(1).map((p) => p.label);

  function buildForm(item) {
    const table = el('ranks');
    table.replaceChildren();
    const head = table.insertRow();
    head.appendChild(document.createElement('th')).textContent = 'criterion';
    for (const label of options(item)) head.appendChild(document.createElement('th')).textContent = label;
    const saved = ratings[item.id] || {};
    for (const criterion of data.criteria) {
      const row = table.insertRow();
      row.insertCell().textContent = criterion.title;
      for (const label of options(item)) {
        const select = document.createElement('select');
        select.name = `${criterion.key}:${label}`;
        select.add(new Option('–', ''));
        options(item).forEach((_, r) => select.add(new Option(String(r + 1), String(r + 1))));
        select.value = String((saved[criterion.key] || {})[label] || '');
        select.addEventListener('change', () => keep(item));
        row.insertCell().appendChild(select);
      }
    }
  }

  function current(item) {
    const out = {};
    for (const criterion of data.criteria) {
      out[criterion.key] = {};
      for (const label of options(item)) {
        const value = el('ranks').querySelector(`select[name="${criterion.key}:${label}"]`).value;
        if (value) out[criterion.key][label] = Number(value);
      }
    }
    return out;
  }

  function keep(item) {
    ratings[item.id] = current(item);
    localStorage.setItem(storeKey, JSON.stringify(ratings));
  }

  /* The problem with an item's ranks, or '' when each criterion ranks every result once. */
  function problem(item) {
    const given = ratings[item.id] || {};
    const n = options(item).length;
    for (const criterion of data.criteria) {
      const ranks = Object.values(given[criterion.key] || {});
      if (ranks.length < n) return `rank every result for "${criterion.title}"`;
      if (new Set(ranks).size < n) return `use each rank once for "${criterion.title}"`;
    }
    return '';
  }

  async function showItem(i) {
    index = i;
    const item = data.items[i];
    el('progress').textContent = `item ${i + 1} of ${data.items.length} (${item.id})`;
    el('previous').disabled = i === 0;
    el('next').textContent = i + 1 === data.items.length ? 'Finish' : 'Next item';
    buildForm(item);
    document.body.dataset.ready = '';
    await player.show(item.panels);
    document.body.dataset.ready = '1';
    document.body.dataset.item = item.id;
  }

  function csvText() {
    const rater = (el('rater').value || 'anonymous').replace(/[",\n\r]/g, ' ');
    const lines = ['rater,study,item,criterion,option,rank'];
    for (const item of data.items) {
      const given = ratings[item.id] || {};
      for (const criterion of data.criteria) {
        for (const [label, rank] of Object.entries(given[criterion.key] || {})) {
          lines.push([rater, data.study_id, item.id, criterion.key, label, rank].join(','));
        }
      }
    }
    return lines.join('\n') + '\n';
  }

  el('previous').addEventListener('click', () => index > 0 && showItem(index - 1).catch(fail));
  el('next').addEventListener('click', () => {
    const item = data.items[index];
    keep(item);
    const wrong = problem(item);
    if (wrong) return say(wrong);
    if (index + 1 < data.items.length) {
      say('');
      showItem(index + 1).catch(fail);
    } else {
      const open = data.items.filter((it) => problem(it));
      say(open.length ? `${open.length} items are not ranked yet` : 'all items ranked: export the CSV', !open.length);
    }
  });
  el('export').addEventListener('click', () => {
    keep(data.items[index]);
    const text = csvText();
    const box = el('csv');
    box.value = text;
    box.hidden = false;
    const link = document.createElement('a');
    link.href = URL.createObjectURL(new Blob([text], { type: 'text/csv' }));
    link.download = `ratings-${data.study_id}.csv`;
    document.body.appendChild(link);
    link.click();
    link.remove();
  });
  showItem(0).catch(fail);
})();
