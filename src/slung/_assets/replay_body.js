// The replay's code for a rigid-body load, spliced into replay.html at its __BODY_*__ markers
// (slung.replay); a point-mass page carries none of it. Each "//@@ NAME" starts the part for __NAME__.
//@@ BODY_SETUP
  // a rigid-body load: its outline, the closed polygon through the attachment points x_L + R(q_L) r_i,
  // and a translucent fan from x_L to it; the cables end at the attachment points
  const ENDS = blob("ends", Float32Array);     // (rows, n, 3) m
  const outline = new THREE.LineLoop(new THREE.BufferGeometry(), new THREE.LineBasicMaterial({ color: 0x2c3e50 }));
  outline.geometry.setAttribute("position", new THREE.BufferAttribute(new Float32Array(3 * n), 3));
  const fan = new THREE.Mesh(new THREE.BufferGeometry(), new THREE.MeshBasicMaterial(
    { color: 0x2c3e50, transparent: true, opacity: 0.35, side: THREE.DoubleSide, depthWrite: false }));
  fan.geometry.setAttribute("position", new THREE.BufferAttribute(new Float32Array(3 * (n + 1)), 3));
  const fanIdx = [];
  for (let i = 0; i < n; i++) fanIdx.push(0, 1 + i, 1 + (i + 1) % n);
  fan.geometry.setIndex(fanIdx);
  outline.frustumCulled = fan.frustumCulled = false;
  scene.add(outline, fan);
  load.scale.setScalar(0.4);  // the centre x_L, smaller: the body is the outline
//@@ BODY_CABLE
      { const e = 3 * (k * n + i); pos[3] = ENDS[e]; pos[4] = ENDS[e + 1]; pos[5] = ENDS[e + 2]; }
//@@ BODY_FRAME
    {
      const o = outline.geometry.attributes.position, f = fan.geometry.attributes.position;
      o.array.set(ENDS.subarray(3 * n * k, 3 * n * (k + 1)));
      f.array.set(XL.subarray(3 * k, 3 * k + 3));
      f.array.set(o.array, 3);
      o.needsUpdate = f.needsUpdate = true;
    }
//@@ BODY_API
    // a rigid-body load only: where each cable ends, the outline's vertices (m), how many are drawn
    cableEnds: () => cables.map(l => Array.from(l.geometry.attributes.position.array.slice(3, 6))),
    bodyOutline: () => { const a = outline.geometry.attributes.position.array, o = [];
                         for (let i = 0; i < n; i++) o.push([a[3 * i], a[3 * i + 1], a[3 * i + 2]]); return o; },
    bodyDrawn: () => outline.visible ? outline.geometry.attributes.position.count : 0,
    setBody: on => { outline.visible = fan.visible = !!on; render(); },
