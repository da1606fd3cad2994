"""Studies: many throwers, the footage's predictions against the observed outcomes.

``stats``     the statistics (binomial intervals, cluster-robust means, random effects, the
              test of predicted against observed): pure functions of arrays;
``analysis``  study.json's content from one record per toss (pure);
``faces``     the start face read from the footage (sign of N·K in the first flight frame);
``simulate``  a study simulator without rendering (outcomes from the exact motion);
``load``      the records from a batch and the tosses' toss.json files (I/O);
``figures``, ``html``  the study's figures and page.

The command is ``coinvision study ROOT`` (``coinvision.commands.study``); the file contract is
``docs/study-json.md``.
"""
