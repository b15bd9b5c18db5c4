source: synthetic
seed: 0
answers:
- stamp: 0.0
  latency_s: 1.8
  proposals:
  - category: traffic cone
    phrase: orange traffic cone
    action: EXTEND
    confidence: 0.92
    mode: AROUND
    extent: medium
  - category: curtain
    phrase: hanging fabric curtain
    action: REMOVE
    confidence: 0.86
  - category: floor cable
    phrase: black cable on the floor
    action: ADD
    confidence: 0.81
  - category: box
    phrase: cardboard box
    action: ADD
    confidence: 0.5
- stamp: 5.0
  latency_s: 1.8
  proposals:
  - category: traffic cone
    phrase: orange traffic cone
    action: EXTEND
    confidence: 0.92
    mode: AROUND
    extent: medium
  - category: curtain
    phrase: hanging fabric curtain
    action: REMOVE
    confidence: 0.86
  - category: floor cable
    phrase: black cable on the floor
    action: ADD
    confidence: 0.81
  - category: box
    phrase: cardboard box
    action: ADD
    confidence: 0.5
- stamp: 10.0
  latency_s: 1.8
  proposals:
  - category: traffic cone
    phrase: orange traffic cone
    action: EXTEND
    confidence: 0.92
    mode: AROUND
    extent: medium
  - category: curtain
    phrase: hanging fabric curtain
    action: REMOVE
    confidence: 0.86
  - category: floor cable
    phrase: black cable on the floor
    action: ADD
    confidence: 0.81
  - category: box
    phrase: cardboard box
    action: ADD
    confidence: 0.5
- stamp: 15.0
  latency_s: 1.8
  proposals:
  - category: traffic cone
    phrase: orange traffic cone
    action: EXTEND
    confidence: 0.92
    mode: AROUND
    extent: medium
  - category: curtain
    phrase: hanging fabric curtain
    action: REMOVE
    confidence: 0.86
  - category: floor cable
    phrase: black cable on the floor
    action: ADD
    confidence: 0.81
  - category: box
    phrase: cardboard box
    action: ADD
    confidence: 0.5
- stamp: 20.0
  latency_s: 1.8
  proposals:
  - category: traffic cone
    phrase: orange traffic cone
    action: EXTEND
    confidence: 0.92
    mode: AROUND
    extent: medium
  - category: curtain
    phrase: hanging fabric curtain
    action: REMOVE
    confidence: 0.86
  - category: floor cable
    phrase: black cable on the floor
    action: ADD
    confidence: 0.81
  - category: box
    phrase: cardboard box
    action: ADD
    confidence: 0.5
- stamp: 25.0
  latency_s: 1.8
  proposals:
  - category: traffic cone
    phrase: orange traffic cone
    action: EXTEND
    confidence: 0.92
    mode: AROUND
    extent: medium
  - category: curtain
    phrase: hanging fabric curtain
    action: REMOVE
    confidence: 0.86
  - category: floor cable
    phrase: black cable on the floor
    action: ADD
    confidence: 0.81
  - category: box
    phrase: cardboard box
    action: ADD
    confidence: 0.5
- stamp: 30.0
  latency_s: 1.8
  proposals:
  - category: traffic cone
    phrase: orange traffic cone
    action: EXTEND
    confidence: 0.92
    mode: AROUND
    extent: medium
  - category: curtain
    phrase: hanging fabric curtain
    action: REMOVE
    confidence: 0.86
  - category: floor cable
    phrase: black cable on the floor
    action: ADD
    confidence: 0.81
  - category: box
    phrase: cardboard box
    action: ADD
    confidence: 0.5
