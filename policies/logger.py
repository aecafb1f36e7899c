"""Run directory logging shared by every algorithm: config.yaml, episodes.csv, losses.csv, evals.csv,
TensorBoard events, and a progress bar with env steps/s, updates/s and recent return."""
import collections
import csv
import os
import sys
import time

import yaml


class CsvLog:
    """Append-only CSV whose header is fixed by the first row; flushed per row so a crash loses nothing."""

    def __init__(self, path):
        self.path = path
        self._file = None
        self._writer = None
        self._fields = None
        if os.path.exists(path) and os.path.getsize(path) > 0:
            with open(path, newline='') as f:
                self._fields = next(csv.reader(f), None)

    def drop_after(self, step):
        """Drop the rows of steps after `step` (atomically): a run resumed from its checkpoint at `step` redoes
        them, so the interrupted process's rows past it would appear twice."""
        if self._file is not None:  # our own append handle would go on writing into the replaced file
            raise RuntimeError('drop_after must come before the first write')
        if self._fields is None or 'step' not in self._fields:
            return 0
        with open(self.path, newline='') as f:
            rows = list(csv.DictReader(f))
        keep = [r for r in rows if not r['step'] or float(r['step']) <= step]
        if len(keep) == len(rows):
            return 0
        tmp = self.path + '.tmp'
        with open(tmp, 'w', newline='') as f:
            w = csv.DictWriter(f, fieldnames=self._fields, extrasaction='ignore')
            w.writeheader()
            w.writerows(keep)
        os.replace(tmp, self.path)
        return len(rows) - len(keep)

    def write(self, row):
        if self._file is None:
            fresh = self._fields is None
            self._file = open(self.path, 'a', newline='')
            if fresh:
                self._fields = list(row)
            self._writer = csv.DictWriter(self._file, fieldnames=self._fields, extrasaction='ignore')
            if fresh:
                self._writer.writeheader()
        self._writer.writerow(row)
        self._file.flush()

    def close(self):
        if self._file:
            self._file.close()
            self._file = None


def read_csv(path):
    with open(path, newline='') as f:
        return list(csv.DictReader(f))


class RunLogger:
    def __init__(self, run_dir, config, total_steps, tensorboard=True, progress=True, start_step=0, start_updates=0,
                 start_wall=0.0):
        """start_*: a resumed run's counts at its checkpoint; start_wall its training seconds so far, so the
        wall_s column adds up over every process of the run (the time between the checkpoint and an
        interruption, redone by the resumed run, is not counted twice)."""
        os.makedirs(run_dir, exist_ok=True)
        self.run_dir = run_dir
        with open(os.path.join(run_dir, 'config.yaml'), 'w') as f:
            yaml.safe_dump(config, f, sort_keys=True)
        self.episodes = CsvLog(os.path.join(run_dir, 'episodes.csv'))
        self.losses = CsvLog(os.path.join(run_dir, 'losses.csv'))
        self.evals = CsvLog(os.path.join(run_dir, 'evals.csv'))
        if start_step:
            for log in (self.episodes, self.losses, self.evals):
                log.drop_after(start_step)
        self.tb = None
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter
                # purge_step: TensorBoard hides the earlier processes' events from this step on, as the CSVs drop
                # their rows past the checkpoint (a resumed run redoes those steps)
                self.tb = SummaryWriter(os.path.join(run_dir, 'tb'), purge_step=start_step + 1 if start_step else None)
            except ImportError:  # tensorboard is optional at run time
                self.tb = None
        self.recent = collections.deque(maxlen=20)
        self.t0 = time.time() - float(start_wall or 0.0)
        self.start_step = start_step
        # a resumed run starts from its checkpoint's counts: rates are of what this process does
        self._last = (time.time(), start_step, start_updates)
        self.bar = None
        self.total_steps = total_steps
        # A live bar on a terminal; in logs (CI, background runs) a plain line every 30 s instead.
        self.tty = progress and sys.stderr.isatty()
        self.line_every = 30.0
        if self.tty:
            from tqdm import tqdm
            self.bar = tqdm(total=total_steps, initial=start_step, unit='step', dynamic_ncols=True, file=sys.stderr)

    def wall(self):
        """Training seconds of the run so far, over its resumes (what checkpoints store as wall_s)."""
        return round(time.time() - self.t0, 2)

    def episode(self, step, ret, length, **extra):
        self.recent.append(ret)
        self.episodes.write({'step': step, 'return': ret, 'length': length,
                             'wall_s': round(time.time() - self.t0, 2), **extra})
        if self.tb:
            self.tb.add_scalar('episode/return', ret, step)
            self.tb.add_scalar('episode/length', length, step)

    def scalars(self, step, **values):
        self.losses.write({'step': step, **values})
        if self.tb:
            for k, v in values.items():
                self.tb.add_scalar('train/' + k, v, step)

    def evaluation(self, step, mean, std, returns):
        self.evals.write({'step': step, 'mean': mean, 'std': std, 'episodes': len(returns),
                          'wall_s': round(time.time() - self.t0, 2)})
        if self.tb:
            self.tb.add_scalar('eval/return', mean, step)

    def progress(self, step, updates):
        """Called every step; cheap except every ~0.5 s (bar) or every `line_every` s (plain lines in logs)."""
        now = time.time()
        # bar: every 0.5 s; log lines: rates over the whole interval since the last line (a short window would
        # often be the one an evaluation just ran in, and print a tenth of the real rate)
        t, s, u = self._last
        if now - t < (0.5 if self.bar else self.line_every) or not (self.bar or self.line_every):
            return
        self._last = (now, step, updates)
        recent = sum(self.recent) / len(self.recent) if self.recent else float('nan')
        text = '%.0f steps/s %.0f upd/s return %.1f' % ((step - s) / (now - t), (updates - u) / (now - t), recent)
        if self.bar:
            self.bar.n = step
            self.bar.set_postfix_str(text, refresh=True)
        else:
            print('[progress] step %d/%d  %s' % (step, self.total_steps, text), file=sys.stderr, flush=True)

    def close(self):
        for c in (self.episodes, self.losses, self.evals):
            c.close()
        if self.tb:
            self.tb.close()
        if self.bar:
            self.bar.close()
